"""Fault classes of the reliability campaign: each ends in one line and a non-zero exit, with no
traceback and no partial output (output paths, the output set, flags, synth --out, the batch lock,
orphaned workers, a closed stdout, library prints on stdout)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from forceopt.cli.main import main
from forceopt.data.fileio import write_dir_atomically
from forceopt.errors import ForceoptError

ROOT = Path(__file__).resolve().parents[2]


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if not line.startswith(("pybullet build time", "argv[0]"))]
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _first_id(root):
    from forceopt.data.datasetforce import DatasetForce

    return DatasetForce(root).sequence_ids("test")[0]


def test_fit_output_path_is_checked_before_any_work(micro_dataset, tmp_path, capsys, monkeypatch):
    import forceopt.fit as fit_pkg

    monkeypatch.setattr(fit_pkg, "fit_sequence", lambda *a, **k: pytest.fail("fitted before the path check"))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    sid = _first_id(micro_dataset)
    assert main(["fit", "--sequence", sid, "--data", str(micro_dataset), "--out", str(blocker)]) == 2
    assert "exists and is not a folder" in _one_line_error(capsys)
    assert main(["fit", "--sequence", sid, "--data", str(micro_dataset), "--out", str(blocker / "sub")]) == 2
    assert "is not a folder" in _one_line_error(capsys)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    assert main(["fit", "--sequence", sid, "--data", str(micro_dataset), "--out", str(mine)]) == 2
    assert "holds files this command did not write (thesis.tex)" in _one_line_error(capsys)
    assert (mine / "thesis.tex").read_text() == "precious"


def test_non_finite_flag_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit", "--sequence", "x", "--w-smooth", "inf"])
    assert e.value.code == 2
    assert "--w-smooth: 'inf' is not a finite number" in _one_line_error(capsys)
    with pytest.raises(ForceoptError, match="w_smooth: must be a finite number"):
        from forceopt.fit import FitConfig

        FitConfig(w_smooth=float("nan"))


def test_output_set_is_swapped_whole(tmp_path, monkeypatch):
    owned = frozenset({"a", "b", "c"})
    out = tmp_path / "out"
    write_dir_atomically(out, {"a": b"1", "b": b"1"}, owned)
    write_dir_atomically(out, {"a": b"2", "c": b"2"}, owned)  # "b" (a stale pseudo-label) must go
    assert sorted(p.name for p in out.iterdir()) == ["a", "c"] and (out / "a").read_bytes() == b"2"
    calls = []

    def full_disk(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError):
        write_dir_atomically(out, {"a": b"3", "b": b"3"}, owned)
    assert sorted(p.name for p in out.iterdir()) == ["a", "c"] and (out / "a").read_bytes() == b"2"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no hidden leftovers


def test_failed_refit_removes_the_stale_pseudo_label(box_sequence, tmp_path):
    from forceopt.fit import FitConfig, fit_sequence, write_fit_outputs

    r = fit_sequence(box_sequence, FitConfig(max_iter=3, warm_start=False))
    out = write_fit_outputs(r, tmp_path / "fit")
    assert (out / "pseudo_label.json").exists() and (out / "pseudo_label.meta.json").exists()
    failed = dataclasses.replace(r, status="failed", message="diverged")
    write_fit_outputs(failed, out)
    assert not (out / "pseudo_label.json").exists() and not (out / "pseudo_label.meta.json").exists()
    assert json.loads((out / "result.json").read_text())["summary"]["status"] == "failed"


def test_synth_refuses_a_non_empty_out_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "old_image.jpeg").write_text("old")
    argv = ["data", "synth", "--preset", "micro", "--out", str(out), "--no-render", "--quiet"]
    assert main(argv) == 2
    assert "not empty; pass --overwrite" in _one_line_error(capsys)
    assert main(argv + ["--overwrite"]) == 0
    assert not (out / "old_image.jpeg").exists() and (out / "annotations").is_dir()


def test_second_batch_into_the_same_folder_is_refused(tmp_path):
    from forceopt.data.fileio import folder_lock
    from forceopt.fit.batch import run_items

    out = tmp_path / "batch"
    out.mkdir()
    with folder_lock(out, "test", "-"), pytest.raises(ForceoptError, match="batch folder .*another run is using it"):
        run_items(["a"], _never, out, progress=False)


def _never(item_id):
    raise AssertionError("must not run")


def test_closed_stdout_ends_quietly(micro_dataset):
    r, w = os.pipe()
    os.close(r)  # nobody reads: the first write fails with EPIPE
    proc = subprocess.run([sys.executable, "-m", "forceopt", "data", "list", "--data", str(micro_dataset)],
                          stdout=w, stderr=subprocess.PIPE, env=_env(), timeout=120)
    os.close(w)
    assert proc.returncode == 141
    assert b"Traceback" not in proc.stderr and b"BrokenPipe" not in proc.stderr


def test_library_prints_stay_off_stdout(micro_dataset, tmp_path):
    sid = _first_id(micro_dataset)
    proc = subprocess.run([sys.executable, "-m", "forceopt", "fit", "--sequence", sid, "--data", str(micro_dataset),
                           "--sim", "pybullet", "--max-iter", "1", "--warm-max-iter", "1", "--out",
                           str(tmp_path / "o"), "--json"], capture_output=True, env=_env(), timeout=600)
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    lines = proc.stdout.decode().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["sequence"] == sid
    assert b"argv[0]=" in proc.stderr or b"pybullet build time" in proc.stderr


def test_batch_workers_exit_when_the_parent_dies(tmp_path):
    pids = tmp_path / "pids"
    pids.mkdir()
    script = (
        "import sys; from forceopt.fit.batch import run_items; from tests.fit.test_faults import sleepy_task;"
        f"run_items(['a', 'b'], sleepy_task, {str(tmp_path / 'out')!r}, jobs=2, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", script], env={**_env(), "FAULT_PIDS": str(pids)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    workers = [int(p.name) for p in pids.iterdir()]
    assert len(workers) == 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 20
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def sleepy_task(item_id):
    (Path(os.environ["FAULT_PIDS"]) / str(os.getpid())).write_text(item_id)
    time.sleep(120)
    raise AssertionError("outlived its parent")


def test_verdict_notes_frames_with_few_keypoints(box_sequence):
    """Reported as a note, not a reason: such clips are no less accurate (results/fit_verdict.md)."""
    from forceopt.fit import FitConfig, fit_sequence

    vis = box_sequence.visible.copy()
    vis[4, 2:] = False  # two keypoints left in frame 4
    seq = dataclasses.replace(box_sequence, visible=vis,
                              keypoints_px=np.where(vis[..., None], box_sequence.keypoints_px, np.nan))
    r = fit_sequence(seq, FitConfig(max_iter=5))
    assert any("fewer than 3 visible keypoints (first: frame 4)" in x for x in r.verdict.notes)
    assert not any("visible keypoints" in x for x in r.verdict.reasons)
    assert r.summary_dict()["verdict_notes"] == list(r.verdict.notes)
