"""The generic resumable batch runner, with stub tasks: resume after SIGKILL, failures, merged file."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from forceopt.data.fileio import atomic_write_json
from forceopt.errors import ForceoptError
from forceopt.fit.batch import config_fingerprint, run_items
from forceopt.fit.batch_store import BatchStore, ItemResult, safe_name
from tests.common import sigkill_once_records_exist
from tests.fit.batch_stubs import STUB_SECONDS, StubTask, expected_labels, item_ids, read_calls

REPO = Path(__file__).resolve().parents[2]


def _assert_merged(path: Path, ids: list[str]) -> None:
    merged = json.loads(path.read_text())
    expected = {}
    for i in ids:
        expected.update(expected_labels(i))
    assert merged == expected


def _visible_files(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if not p.name.startswith("."))


def _kill_mid_run(argv: list[str], items_dir: Path, at_least: int) -> None:
    """Run ``python -m tests.fit.batch_stubs *argv`` and SIGKILL it once ``at_least`` records exist."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sigkill_once_records_exist([sys.executable, "-m", "tests.fit.batch_stubs", *argv], items_dir, at_least,
                               cwd=REPO, env=env)


def _check_no_corrupt_file(items_dir: Path) -> None:
    for p in _visible_files(items_dir):
        json.loads(p.read_text())  # every visible record parses (temp files are hidden)


def test_sigkill_mid_batch_then_rerun_redoes_nothing_finished(tmp_path):
    out, log1, log2 = tmp_path / "out", str(tmp_path / "calls1.log"), str(tmp_path / "calls2.log")
    n = 12
    ids = item_ids(n)
    _kill_mid_run(["items", str(n), str(out), log1, "0.4", "2"], out / "items", at_least=3)

    items = out / "items"
    store = BatchStore(out)
    _check_no_corrupt_file(items)
    finished_ids = [i for i in ids if store.read_result(i) is not None]
    assert 3 <= len(finished_ids) < n and len(finished_ids) == len(_visible_files(items))
    mtimes = {i: store.result_path(i).stat().st_mtime_ns for i in finished_ids}

    summary = run_items(ids, StubTask(log2), out, split="train", jobs=2, progress=False)
    assert summary.ok and summary.n_skipped == len(finished_ids) and summary.n_computed == n - len(finished_ids)
    rerun_calls = read_calls(log2)
    assert sorted(rerun_calls) == sorted(set(ids) - set(finished_ids))  # each unfinished once, no finished one
    assert {i: store.result_path(i).stat().st_mtime_ns for i in finished_ids} == mtimes
    assert not [p for p in items.iterdir() if p.name.startswith(".")], "temp files left behind"
    _assert_merged(summary.merged_path, ids)

    # a third run is a no-op
    again = run_items(ids, StubTask(log2), out, split="train", jobs=1, progress=False)
    assert again.n_skipped == n and again.n_computed == 0 and len(read_calls(log2)) == len(rerun_calls)


def test_sigkill_mid_run_batch_then_rerun(tmp_path):
    """The same through run_batch (dataset reader, FitTask, per-sequence outputs, merged labels)."""
    from forceopt.data.datasetforce import DatasetForce, read_pseudo_labels
    from forceopt.fit.batch import run_batch
    from tests.annotate.synthetic import write_box_dataset
    from tests.fit.batch_stubs import StubFitConfig, stub_fit, stub_write

    root, out = tmp_path / "data", tmp_path / "out"
    write_box_dataset(root, seed=1, n_frames=18)  # 9 train sequences
    ids = DatasetForce(root).sequence_ids("train")
    log1 = str(tmp_path / "calls.log")
    _kill_mid_run(["fit", str(root), str(out), log1, "0.4", "2"], out / "items", at_least=2)
    store = BatchStore(out, config_fingerprint(StubFitConfig(delay=0.4, calls_log=log1)))
    _check_no_corrupt_file(out / "items")
    finished = [i for i in ids if store.read_result(i) is not None]
    assert 2 <= len(finished) < len(ids)
    mtimes = {i: store.result_path(i).stat().st_mtime_ns for i in finished}

    # the same configuration (same fingerprint): only the unfinished sequences are fitted again
    s = run_batch(root, "train", StubFitConfig(delay=0.4, calls_log=log1), out, jobs=2, progress=False,
                  fit_fn=stub_fit, write_fn=stub_write)
    calls_after_kill = read_calls(log1)
    assert s.ok and s.n_skipped == len(finished) and s.n_computed == len(ids) - len(finished)
    assert {i: store.result_path(i).stat().st_mtime_ns for i in finished} == mtimes
    redone = calls_after_kill[len(calls_after_kill) - s.n_computed:]
    assert sorted(redone) == sorted(set(ids) - set(finished))
    assert len(read_pseudo_labels(s.merged_path)) == len(ids)


def test_failure_is_recorded_batch_continues_and_rerun_retries(tmp_path):
    ids = item_ids(6)
    bad = ids[2]
    log = str(tmp_path / "calls.log")
    s = run_items(ids, StubTask(log, fail_ids=frozenset({bad})), tmp_path, split="val", jobs=2, progress=False)
    assert [f.item_id for f in s.failures] == [bad]
    assert s.failures[0].error_type == "RuntimeError"
    assert s.failures[0].reason == f"solver diverged on {bad} (second line)"  # one line
    assert "Traceback" in BatchStore(tmp_path).read_failure(bad).traceback
    assert s.n_computed == 5
    assert json.loads((tmp_path / "failures.json").read_text())[0]["item_id"] == bad
    _assert_merged(s.merged_path, [i for i in ids if i != bad])
    assert s.merged_path.name == "pseudo_labels_val.json"
    assert s.metric_medians["kp_error_px"] == pytest.approx(len(ids[0]) * 0.1)
    assert s.item_seconds_total == pytest.approx(5 * STUB_SECONDS)  # the failed item has no time

    kept = run_items(ids, StubTask(log, fail_ids=frozenset({bad})), tmp_path, split="val", progress=False,
                     retry_failed=False)
    assert [f.item_id for f in kept.failures] == [bad] and kept.n_computed == 0
    assert read_calls(log).count(bad) == 1

    retried = run_items(ids, StubTask(log), tmp_path, split="val", progress=False)
    assert retried.ok and retried.n_computed == 1 and retried.n_skipped == 5
    assert retried.item_seconds_total == pytest.approx(6 * STUB_SECONDS)  # resumed items count too
    assert "own time sums to 3 s" in retried.format()
    assert not BatchStore(tmp_path).error_path(bad).exists()
    assert json.loads((tmp_path / "failures.json").read_text()) == []
    _assert_merged(retried.merged_path, ids)


def test_torn_invalid_or_stale_records_are_redone(tmp_path):
    ids = item_ids(4)
    log = str(tmp_path / "calls.log")
    run_items(ids, StubTask(log), tmp_path, fingerprint="cfgA", progress=False)
    store = BatchStore(tmp_path, "cfgA")
    full = store.result_path(ids[0]).read_text()
    store.result_path(ids[0]).write_text(full[: len(full) // 2])  # a torn (non-atomic) write
    d = json.loads(store.result_path(ids[1]).read_text())
    d["pseudo_labels"] = {"a__b": [[[0.0, 0.0, 0.0]] * 5] * 2}  # 2 frames of forces for a 2-frame key
    atomic_write_json(store.result_path(ids[1]), d)
    s = run_items(ids, StubTask(log), tmp_path, fingerprint="cfgA", progress=False)
    assert s.n_computed == 2 and s.n_skipped == 2
    assert read_calls(log)[4:] == [ids[0], ids[1]]
    _assert_merged(s.merged_path, ids)
    # another configuration: nothing is reused
    s2 = run_items(ids, StubTask(log), tmp_path, fingerprint="cfgB", progress=False)
    assert s2.n_computed == 4 and s2.n_skipped == 0 and s2.n_stale == 4
    assert "4 redone: made with another configuration" in s2.format()


def test_dead_worker_is_a_recorded_failure_not_a_stop(tmp_path):
    ids = item_ids(5)
    crash = ids[1]
    s = run_items(ids, StubTask(str(tmp_path / "c.log"), crash_ids=frozenset({crash})), tmp_path, jobs=2,
                  max_pool_restarts=1, progress=False)
    failed = {f.item_id: f for f in s.failures}
    assert crash in failed and failed[crash].error_type == "TerminatedWorkerError"
    store = BatchStore(tmp_path)
    for i in ids:  # every item is accounted for
        assert (store.read_result(i) is not None) != (store.read_failure(i) is not None)


def test_merge_conflict_and_bad_inputs(tmp_path):
    store = BatchStore(tmp_path)
    a = ItemResult("a", "ok", {"t0__t1": [[[1.0, 0, 0]] * 5]})
    b = ItemResult("b", "ok", {"t0__t1": [[[2.0, 0, 0]] * 5]})
    with pytest.raises(ForceoptError, match="disagree on clip 't0__t1'"):
        store.write_merged("train", [a, b])
    with pytest.raises(ForceoptError, match="must be \\(1, 5, 3\\)"):
        store.write_result(ItemResult("c", "ok", {"t0__t1": [[1.0, 2.0, 3.0]]}))
    with pytest.raises(ForceoptError, match="jobs"):
        run_items(["a"], StubTask(str(tmp_path / "l")), tmp_path, jobs=0)
    with pytest.raises(ForceoptError, match="loky, ray, dask"):
        run_items(["a"], StubTask(str(tmp_path / "l")), tmp_path, backend="spark")
    with pytest.raises(ForceoptError, match="duplicates"):
        run_items(["a", "a"], StubTask(str(tmp_path / "l")), tmp_path)


def test_safe_name_is_reversible_and_fingerprint_stable():
    names = ["obj/s01", "a~b", "x y:z", "019_pitcher_base/2019-01-01 10:00:00.5"]
    encoded = [safe_name(n) for n in names]
    assert len(set(encoded)) == len(names) and all("/" not in e and " " not in e for e in encoded)
    from dataclasses import dataclass

    @dataclass
    class Cfg:
        mu: float = 0.5
        solver: str = "scipy"

    assert config_fingerprint(Cfg()) == config_fingerprint(Cfg()) != config_fingerprint(Cfg(mu=0.6))


@pytest.mark.slow  # starting a local Ray / Dask cluster takes ~5-12 s on 2 cores
@pytest.mark.parametrize("backend", ["dask", "ray"])
def test_cluster_backend_tiny_run(tmp_path, backend):
    pytest.importorskip({"dask": "distributed", "ray": "ray"}[backend])
    ids = item_ids(4)
    s = run_items(ids, StubTask(str(tmp_path / "c.log"), fail_ids=frozenset({ids[3]})), tmp_path,
                  jobs=2, backend=backend, progress=False)
    assert s.n_computed == 3 and [f.item_id for f in s.failures] == [ids[3]]
    _assert_merged(s.merged_path, ids[:3])


@pytest.mark.slow  # starts a Dask cluster
def test_dask_backend_joins_a_running_scheduler_and_leaves_it_running(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        ids = item_ids(3)
        s = run_items(ids, StubTask(str(tmp_path / "c.log")), tmp_path, jobs=2, backend="dask",
                      address=cluster.scheduler_address, progress=False)
        assert s.ok and s.n_computed == 3
        _assert_merged(s.merged_path, ids)
        with distributed.Client(cluster.scheduler_address) as client:  # still up
            assert len(client.scheduler_info()["workers"]) == 2
