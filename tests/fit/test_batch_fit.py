"""run_batch, the pseudo-labeller: with a stand-in fitter, and end to end through `forceopt fit --split`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forceopt.data.datasetforce import DatasetForce, read_pseudo_labels
from forceopt.fit.batch import run_batch
from forceopt.fit.batch_store import BatchStore, safe_name
from tests.annotate.synthetic import write_box_dataset
from tests.fit.batch_stubs import StubFitConfig, stub_fit, stub_forces, stub_write


def test_run_batch_labels_every_sequence_of_the_split_and_resumes(tmp_path):
    root, out = tmp_path / "data", tmp_path / "out"
    write_box_dataset(root, seed=4)
    ds = DatasetForce(root)
    ids = ds.sequence_ids("train")
    bad = ids[1]
    cfg = StubFitConfig(fail_ids=(bad,))
    s = run_batch(root, "train", cfg, out, jobs=2, progress=False, fit_fn=stub_fit, write_fn=stub_write)
    assert s.n_items == len(ids) and s.n_computed == len(ids) - 1
    assert [(f.item_id, f.error_type) for f in s.failures] == [(bad, "FitFailed")]
    assert s.status_counts == {"converged": len(ids) - 1}
    assert s.metric_medians == {"kp_error_px": 0.25, "iterations": 7.0}

    labels = read_pseudo_labels(s.merged_path)
    assert s.merged_path == out / "pseudo_labels_train.json"
    expected = {ds.load(i).timestamps: stub_forces(ds.load(i), 1.0) for i in ids if i != bad}
    assert labels.keys() == expected.keys()
    for key, forces in expected.items():
        assert np.array_equal(labels[key], forces)
    for i in ids:  # a failed fit's files are written too (they say how it failed)
        text = (out / "sequences" / safe_name(i) / "result.txt").read_text()
        assert text == f"{i} {'failed' if i == bad else 'converged'}\n"

    # another configuration (a different fingerprint): every record is stale and redone
    s2 = run_batch(root, "train", StubFitConfig(), out, progress=False, fit_fn=stub_fit, write_fn=stub_write)
    assert s2.n_skipped == 0 and s2.n_computed == len(ids)
    s3 = run_batch(root, "train", StubFitConfig(), out, progress=False, fit_fn=stub_fit, write_fn=stub_write)
    assert s3.n_skipped == len(ids) and s3.n_computed == 0 and s3.ok
    assert len(read_pseudo_labels(s3.merged_path)) == len(ids)
    assert BatchStore(out).read_failure(bad) is None


def test_forceopt_fit_split_end_to_end_with_the_real_fitter(tmp_path, capsys):
    """`forceopt fit --split` through the CLI: real fit_sequence / write_fit_outputs, 2 loky workers, a
    short iteration cap; the merged file equals the union of the per-sequence pseudo-label files."""
    from forceopt.cli.main import main

    root, out = tmp_path / "data", tmp_path / "out"
    write_box_dataset(root, seed=6, n_frames=12)  # 3 train sequences
    ids = DatasetForce(root).sequence_ids("train")
    argv = ["fit", "--split", "train", "--data", str(root), "--out", str(out), "--jobs", "2", "--max-iter", "2",
            "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_items"] == len(ids) and summary["n_computed"] == len(ids) and summary["n_failed"] == 0
    merged = read_pseudo_labels(out / "pseudo_labels_train.json")
    union = {}
    for i in ids:
        union.update(read_pseudo_labels(out / "sequences" / safe_name(i) / "pseudo_label.json"))
    assert merged.keys() == union.keys() and len(merged) == len(ids)
    for key, forces in union.items():
        assert np.array_equal(merged[key], forces)
    from forceopt.data.pseudo_labels import read_pseudo_label_verdicts

    verdicts = read_pseudo_label_verdicts(out / "pseudo_labels_train.json")  # what learn filters on
    assert verdicts.keys() == merged.keys() and set(verdicts.values()) <= {"ok", "suspect"}
    for i in ids:
        side = json.loads((out / "sequences" / safe_name(i) / "pseudo_label.meta.json").read_text())
        assert verdicts[tuple(read_pseudo_labels(out / "sequences" / safe_name(i) / "pseudo_label.json"))[0]] \
            == side["verdict"]
    assert main(argv) == 0  # resumed: nothing to do
    again = json.loads(capsys.readouterr().out)
    assert again["n_skipped"] == len(ids) and again["n_computed"] == 0
    assert main(argv[:-1]) == 0  # without --json: the human-readable summary on stderr
    assert f"{len(ids)} resumed, 0 failed" in capsys.readouterr().err


@pytest.mark.slow  # ~15-30 s: real fits in a killed and a resumed CLI run
def test_sigkill_of_forceopt_fit_split_then_rerun(tmp_path):
    import subprocess
    import sys

    from tests.common import sigkill_once_records_exist

    root, out = tmp_path / "data", tmp_path / "out"
    write_box_dataset(root, seed=7, n_frames=16)  # 7 train sequences
    ids = DatasetForce(root).sequence_ids("train")
    argv = [sys.executable, "-m", "forceopt", "fit", "--split", "train", "--data", str(root), "--out", str(out),
            "--jobs", "2", "--max-iter", "10", "--json"]
    items = out / "items"
    sigkill_once_records_exist(argv, items, at_least=2, timeout_s=300, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    records = sorted(p for p in items.iterdir() if not p.name.startswith("."))
    for p in records:
        json.loads(p.read_text())
    mtimes = {p.name: p.stat().st_mtime_ns for p in records}
    assert 2 <= len(records) < len(ids)

    done = subprocess.run(argv, check=False, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["n_skipped"] == len(records) and summary["n_computed"] == len(ids) - len(records)
    assert {p.name: p.stat().st_mtime_ns for p in records} == mtimes  # finished ones untouched
    assert len(read_pseudo_labels(out / "pseudo_labels_train.json")) == len(ids)


def test_batch_limit_ids_and_verdict_counts(tmp_path, capsys):
    """--limit N fits the first N ids, --ids FILE exactly those listed (unknown ids: one line, exit 2);
    the summary counts the fits' verdicts."""
    from forceopt.cli.main import main

    root, out = tmp_path / "data", tmp_path / "out"
    write_box_dataset(root, seed=6, n_frames=12)  # 3 train sequences
    ids = DatasetForce(root).sequence_ids("train")
    base = ["fit", "--split", "train", "--data", str(root), "--max-iter", "2", "--warm-max-iter", "1", "--json"]
    assert main(base + ["--out", str(out / "a"), "--limit", "1"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["n_items"] == 1 and sum(s["verdict_counts"].values()) == 1
    assert set(s["verdict_counts"]) <= {"ok", "suspect"}
    listing = tmp_path / "ids.txt"
    listing.write_text(f"{ids[2]}\n\n{ids[0]}\n")
    assert main(base + ["--out", str(out / "b"), "--ids", str(listing)]) == 0
    assert json.loads(capsys.readouterr().out)["n_items"] == 2
    listing.write_text("no_such_sequence\n")
    assert main(base + ["--out", str(out / "c"), "--ids", str(listing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ids: 1 not in split 'train'" in err[0]


def test_batch_hands_each_fit_its_video_frames_and_ground_truth(micro_dataset, tmp_path):
    """The batch draws on the clip's video frames with the ground truth, as the single fit does
    (the same clip_media path); a dataset without images hands over none."""
    ds = DatasetForce(micro_dataset)
    sid = ds.sequence_ids("train")[0]
    out = tmp_path / "out"
    run_batch(micro_dataset, "train", StubFitConfig(), out, progress=False, fit_fn=stub_fit, write_fn=stub_write)
    n = ds.load(sid).n_frames
    assert (out / "sequences" / safe_name(sid) / "media.txt").read_text() == f"{n} True\n"

    root = tmp_path / "box"  # annotations only: no images, no ground truth
    write_box_dataset(root, seed=4)
    run_batch(root, "train", StubFitConfig(), tmp_path / "out2", progress=False, fit_fn=stub_fit, write_fn=stub_write)
    sid2 = DatasetForce(root).sequence_ids("train")[0]
    assert (tmp_path / "out2" / "sequences" / safe_name(sid2) / "media.txt").read_text() == "0 False\n"
