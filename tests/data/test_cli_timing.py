"""Issue 23 §5's reproduction through the CLI: one interior time stamp of an embedded demo recording
removed from the four annotation files (and the ground truth) of a copy of the demo data. A single fit
of a clip across the gap exits 2 with one line and writes nothing; a batch records it as a failed item
and fits the rest; ``data list`` still lists every clip and says how many are refused."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from forceopt.cli.main import main
from forceopt.data.default import default_data_root

OBJECT, SPLIT, DROP = "standin_048_hammer", "test", 5  # frame 5 of the object's test recording


@pytest.fixture(scope="module")
def gap_dataset(tmp_path_factory):
    """A copy of the embedded demo data whose test recording of OBJECT lacks frame DROP."""
    src = default_data_root()
    root = tmp_path_factory.mktemp("gap") / "demo"
    shutil.copytree(src, root)
    ann = root / "annotations"
    clip_map = json.loads((ann / f"{SPLIT}_time_to_clip_ind.json").read_text())[OBJECT]
    t = sorted(clip_map)[DROP]
    clip = clip_map[t]["clip_ind"]
    frame = sorted(k for k, v in clip_map.items() if v["clip_ind"] == clip).index(t)
    for name in (f"{SPLIT}_time_to_clip_ind.json", "time_to_obj_state_fps_30.json",
                 "time_to_keypoint_fps_30.json", "time_to_fingertip_fps_30.json"):
        data = json.loads((ann / name).read_text())
        del data[OBJECT][t]
        (ann / name).write_text(json.dumps(data))
    starts = json.loads((ann / f"{SPLIT}_cleaned_start_states.json").read_text())
    starts["timestamps"] = [s for s in starts["timestamps"] if s != t]
    (ann / f"{SPLIT}_cleaned_start_states.json").write_text(json.dumps(starts))
    with np.load(root / "synthetic" / "ground_truth.npz") as z:
        gt = dict(z)
    for what in ("states", "forces"):
        gt[f"{OBJECT}/{clip}/{what}"] = np.delete(gt[f"{OBJECT}/{clip}/{what}"], frame, axis=0)
    np.savez(root / "synthetic" / "ground_truth.npz", **gt)
    return root, clip, frame, sorted(clip_map)[DROP + 1]


def _err_lines(capsys):
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip() and "pybullet build" not in ln]
    assert not any("Traceback" in ln for ln in err), err
    return err


def test_a_fit_across_a_dropped_frame_is_refused_with_one_line(gap_dataset, tmp_path, capsys):
    root, clip, frame, after = gap_dataset
    sid = f"{OBJECT}-c{clip:03d}-t0001"
    out = tmp_path / "fit"
    assert main(["fit", "--data", str(root), "--sequence", sid, "--out", str(out)]) == 2
    (line,) = _err_lines(capsys)
    assert line.startswith(f"forceopt: error: {root}/annotations/{SPLIT}_time_to_clip_ind.json: sequence {sid}: "
                           "time stamps not evenly spaced"), line
    for words in (f"frame {frame} of {OBJECT} clip {clip} (frame {frame - 1} of the sequence), at {after}",
                  "2.00x the median interval 0.03333 s: 1 dropped frame",
                  f"e.g. {OBJECT}-c{clip:03d}-t{frame:04d}"):
        assert words in line, line
    assert not out.exists()


def test_data_list_lists_every_clip_and_counts_the_refused(gap_dataset, capsys):
    root, clip, frame, _ = gap_dataset
    assert main(["data", "list", "--data", str(root), "--split", SPLIT]) == 0
    out, err = capsys.readouterr()
    ids = [ln.split("\t")[0] for ln in out.splitlines()]
    assert f"{OBJECT}-c{clip:03d}-t0000" in ids and f"{OBJECT}-c{clip:03d}-t{frame:04d}" in ids
    (note,) = [ln for ln in err.splitlines() if ln.strip() and "pybullet build" not in ln]
    assert note.startswith(f"forceopt: {frame} clip(s) have time stamps that are not evenly spaced") and \
        note.endswith(f"are refused (first: {OBJECT}-c{clip:03d}-t0000)"), note


def test_a_batch_records_the_refused_clip_and_fits_the_rest(gap_dataset, tmp_path, capsys):
    root, clip, frame, _ = gap_dataset
    bad, good = f"{OBJECT}-c{clip:03d}-t0000", f"{OBJECT}-c{clip:03d}-t{frame:04d}"
    ids = tmp_path / "ids.txt"
    ids.write_text(f"{bad}\n{good}\n")
    out = tmp_path / "batch"
    code = main(["fit", "--data", str(root), "--split", SPLIT, "--ids", str(ids), "--out", str(out),
                 "--max-iter", "2", "--json"])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 1
    error = json.loads((out / "items" / f"{bad}.error.json").read_text())
    assert "time stamps not evenly spaced" in json.dumps(error) and "1 dropped frame" in json.dumps(error)
    assert (out / "items" / f"{good}.json").is_file()
    labels = json.loads((out / f"pseudo_labels_{SPLIT}.json").read_text())
    assert len(labels) == 1 and summary


@pytest.fixture(scope="module")
def jitter_dataset(tmp_path_factory):
    """A copy of the embedded demo data with frame DROP of OBJECT's test recording stamped 2 % of an
    interval late: jitter, fitted as evenly spaced, with a warning."""
    import datetime as dt

    root = tmp_path_factory.mktemp("jitter") / "demo"
    shutil.copytree(default_data_root(), root)
    ann = root / "annotations"
    t = sorted(json.loads((ann / f"{SPLIT}_time_to_clip_ind.json").read_text())[OBJECT])[DROP]
    late = (dt.datetime.fromisoformat(t) + dt.timedelta(microseconds=667)).isoformat(sep=" ")
    for name in (f"{SPLIT}_time_to_clip_ind.json", "time_to_obj_state_fps_30.json",
                 "time_to_keypoint_fps_30.json", "time_to_fingertip_fps_30.json"):
        data = json.loads((ann / name).read_text())
        data[OBJECT][late] = data[OBJECT].pop(t)
        (ann / name).write_text(json.dumps(data))
    starts = json.loads((ann / f"{SPLIT}_cleaned_start_states.json").read_text())
    starts["timestamps"] = [late if s == t else s for s in starts["timestamps"]]
    (ann / f"{SPLIT}_cleaned_start_states.json").write_text(json.dumps(starts))
    return root


def test_jitter_is_fitted_with_a_warning(jitter_dataset, tmp_path, capsys):
    sid = f"{OBJECT}-c002-t0001"
    assert main(["data", "list", "--data", str(jitter_dataset)]) == 0
    out, err = capsys.readouterr()
    assert sid in out
    (note,) = [ln for ln in err.splitlines() if ln.strip() and "pybullet build" not in ln]
    assert note.startswith(f"forceopt: warning: {DROP + 1} clip(s) have time stamps that jitter by more than 1%") \
        and "(worst: " in note and "2.0%); they are fitted as evenly spaced" in note, note
    assert main(["fit", "--data", str(jitter_dataset), "--sequence", sid, "--out", str(tmp_path / "f"),
                 "--max-iter", "2"]) == 0
    err = _err_lines(capsys)
    assert err[0] == (f"forceopt: warning: {sid}: time stamps jitter by up to 2.0% of the median interval; "
                      "fitted as evenly spaced"), err
