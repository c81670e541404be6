"""Resumable, parallel batch over items (sequences): ``forceopt fit --split S --jobs N``.

:func:`run_items` is generic: it maps a picklable per-item function ``task(item_id) -> ItemResult`` over
ids with joblib, keeps the state on disk through :class:`~forceopt.fit.batch_store.BatchStore` and
returns a :class:`BatchSummary`. :func:`run_batch` is the pseudo-labeller built on it (load a
sequence, ``fit_sequence``, ``write_fit_outputs``, pseudo-labels).

Policy:
- **Resume.** An item whose record ``items/<id>.json`` parses, validates and carries this run's
  configuration fingerprint is skipped; anything else (absent, torn, corrupt, other config) is redone.
  The record is written by the worker as soon as its item finishes, so a SIGKILL loses only the
  items in flight.
- **Failures.** An exception in a task is caught in the worker and written to ``items/<id>.error.json``
  with its type and one-line reason; the batch goes on. A rerun tries failed items again by default
  (failures can be transient: memory, a killed worker); ``retry_failed=False`` keeps them failed.
  A worker process that dies (segfault, OOM kill) breaks joblib's pool: the items still pending are
  resubmitted to a fresh pool up to ``max_pool_restarts`` times, after which they are recorded as
  failed.
- **Backends.** ``loky`` (default, local processes); ``ray`` (``ray.util.joblib.register_ray``; joins
  the cluster at ``address`` or ``RAY_ADDRESS``, else starts a local one) and ``dask`` (a
  ``distributed.Client`` at ``address``, else a local cluster of ``jobs`` single-thread workers), both
  through ``joblib.parallel_config``. On a cluster, ``out_dir`` must be on a file system that every
  worker sees. ``pip install 'forceopt[cluster]'`` brings both.
"""

from __future__ import annotations

import contextlib
import json
import statistics
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from forceopt.errors import ForceoptError
from forceopt.fit.batch_store import BatchStore, ItemFailure, ItemResult, atomic_write_json

BACKENDS = ("loky", "ray", "dask")

TaskFn = Callable[[str], ItemResult]
"""A per-item function: item id -> ItemResult; raises to fail the item. Must be picklable for
``jobs > 1`` (a module-level function or a ``functools.partial`` of one)."""


@dataclass(frozen=True)
class BatchSummary:
    """Outcome of one batch run.

    Attributes:
        split: the split (or any label) the batch ran over.
        out_dir: the batch folder.
        n_items: ids requested.
        n_computed: items run and finished in this run.
        n_skipped: items already finished before this run (resumed).
        failures: items whose last attempt failed (this run, or earlier with ``retry_failed=False``).
        merged_path: the split's merged pseudo-label file (every finished item), or None if none finished.
        seconds: wall time of this run.
        metric_medians: median over finished items of each metric they all report.
    """

    split: str
    out_dir: Path
    n_items: int
    n_computed: int
    n_skipped: int
    failures: tuple[ItemFailure, ...]
    merged_path: Path | None
    seconds: float
    metric_medians: dict[str, float]

    @property
    def n_failed(self) -> int:
        return len(self.failures)

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_json(self) -> dict:
        return {
            "split": self.split, "out_dir": str(self.out_dir), "n_items": self.n_items,
            "n_computed": self.n_computed, "n_skipped": self.n_skipped, "n_failed": self.n_failed,
            "failures": [{"item_id": f.item_id, "error_type": f.error_type, "reason": f.reason}
                         for f in self.failures],
            "merged_path": None if self.merged_path is None else str(self.merged_path),
            "seconds": self.seconds, "metric_medians": self.metric_medians,
        }

    def format(self) -> str:
        """A few human-readable lines: counts, then one line per failure."""
        lines = [f"{self.split}: {self.n_items} items, {self.n_computed} computed, {self.n_skipped} resumed, "
                 f"{self.n_failed} failed in {self.seconds:.1f} s"
                 + (f"; merged pseudo-labels: {self.merged_path}" if self.merged_path else "")]
        lines += [f"  failed {f.item_id}: {f.error_type}: {f.reason}" for f in self.failures]
        return "\n".join(lines)


@dataclass(frozen=True)
class _Outcome:
    """What a worker sends back: small, so that results stay on disk and not in the parent."""

    item_id: str
    ok: bool


def _run_one(task: TaskFn, store: BatchStore, item_id: str) -> _Outcome:
    """Run one item in a worker and record its result or failure atomically (never raises on task errors)."""
    try:
        result = task(item_id)
        if not isinstance(result, ItemResult) or result.item_id != item_id:
            raise TypeError(f"task returned {type(result).__name__} for {item_id!r}, expected its ItemResult")
        store.write_result(result)
        return _Outcome(item_id, True)
    except Exception as e:  # noqa: BLE001 — any task error becomes a recorded failure, by design
        reason = " ".join(str(e).split()) or "(no message)"
        store.write_failure(ItemFailure(item_id, type(e).__name__, reason, traceback.format_exc()))
        return _Outcome(item_id, False)


@contextlib.contextmanager
def _backend_context(backend: str, jobs: int, address: str | None):
    """joblib settings for ``backend``; yields the ``return_as`` mode the backend supports."""
    import joblib

    if backend not in BACKENDS:
        raise ForceoptError(f"backend: unknown {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend == "loky":
        with joblib.parallel_config(backend="loky", n_jobs=jobs):
            yield "generator_unordered"
    elif backend == "ray":
        try:
            import ray
            from ray.util.joblib import register_ray
        except ImportError:
            raise ForceoptError("backend ray: ray is not installed (pip install 'forceopt[cluster]')") from None
        register_ray()
        started = not ray.is_initialized()
        if started:
            ray.init(address=address, num_cpus=None if address else jobs, include_dashboard=False,
                     log_to_driver=False)
        try:
            with joblib.parallel_config(backend="ray", n_jobs=jobs):
                yield "list"  # joblib's ray backend (a multiprocessing pool) returns lists only
        finally:
            if started:
                ray.shutdown()
    else:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ForceoptError("backend dask: dask[distributed] is not installed "
                                "(pip install 'forceopt[cluster]')") from None
        if address:
            client = Client(address)
        else:
            client = Client(LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                         dashboard_address=None))
        try:
            with joblib.parallel_config(backend="dask", n_jobs=jobs):
                yield "generator_unordered"
        finally:
            cluster = client.cluster
            client.close()
            if cluster is not None and not address:
                cluster.close()


def _chunks(items: list[str], size: int) -> Iterable[list[str]]:
    for i in range(0, len(items), size):
        yield items[i:i + size]


def run_items(
    item_ids: Iterable[str],
    task: TaskFn,
    out_dir: str | Path,
    *,
    split: str = "batch",
    jobs: int = 1,
    backend: str = "loky",
    address: str | None = None,
    fingerprint: str = "",
    retry_failed: bool = True,
    max_pool_restarts: int = 2,
    progress: bool = True,
) -> BatchSummary:
    """Run ``task`` over ``item_ids`` resumably (policy in the module docstring).

    Args:
        item_ids: unique ids.
        task: item id -> ItemResult (picklable when ``jobs > 1``).
        out_dir: batch folder; created if needed.
        split: label of the batch; names the merged file ``pseudo_labels_<split>.json``.
        jobs: parallel workers (``-1``: all cores).
        backend: one of :data:`BACKENDS`.
        address: cluster address for ray / dask (None: a local one).
        fingerprint: identifies the configuration; records with another one are redone.
        retry_failed: also rerun items whose previous attempt failed.
        max_pool_restarts: fresh pools after a worker process dies, before pending items are failed.
        progress: show a tqdm bar on stderr.
    """
    from joblib import Parallel, delayed
    from joblib.externals.loky.process_executor import TerminatedWorkerError
    from tqdm import tqdm

    t0 = time.perf_counter()
    ids = list(item_ids)
    if len(set(ids)) != len(ids):
        raise ForceoptError("item ids: duplicates given")
    if not isinstance(jobs, int) or jobs == 0 or jobs < -1:
        raise ForceoptError(f"jobs: must be a positive integer or -1 (all cores), got {jobs!r}")
    if backend not in BACKENDS:
        raise ForceoptError(f"backend: unknown {backend!r}; choose one of {', '.join(BACKENDS)}")
    store = BatchStore(Path(out_dir), fingerprint)
    store.items_dir.mkdir(parents=True, exist_ok=True)
    store.clean_stale_temps()

    done = {i for i in ids if store.read_result(i) is not None}
    old_failed = {i for i in ids if i not in done and store.read_failure(i) is not None}
    todo = [i for i in ids if i not in done and (retry_failed or i not in old_failed)]
    n_skipped = len(done)

    bar = tqdm(total=len(ids), initial=n_skipped, desc=f"fit {split}", unit="seq", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    try:
        if todo:
            with _backend_context(backend, jobs, address) as return_as:
                pending = list(todo)
                for attempt in range(max_pool_restarts + 1):
                    try:
                        # chunks only where joblib cannot stream results (ray): the bar moves per chunk
                        size = len(pending) if return_as != "list" else max(1, 4 * abs(jobs))
                        for chunk in _chunks(pending, size):
                            outs = Parallel(n_jobs=jobs, batch_size=1, return_as=return_as)(
                                delayed(_run_one)(task, store, i) for i in chunk)
                            for _ in outs:
                                bar.update(1)
                        break
                    except TerminatedWorkerError as e:
                        # a worker died: whatever has no record yet is still pending
                        pending = [i for i in pending if store.read_result(i) is None
                                   and store.read_failure(i) is None]
                        if attempt == max_pool_restarts:
                            reason = " ".join(str(e).split())[:300]
                            for i in pending:
                                store.write_failure(ItemFailure(i, "TerminatedWorkerError",
                                                                f"a worker process died while pending: {reason}"))
    finally:
        bar.close()

    results = [r for r in (store.read_result(i) for i in ids) if r is not None]
    finished = {r.item_id for r in results}
    failures = [f for f in (store.read_failure(i) for i in ids if i not in finished) if f is not None]
    computed = len(results) - n_skipped  # from disk: also counts items finished before a pool crash
    store.write_failures(failures)
    merged = store.write_merged(split, results) if results else None
    summary = BatchSummary(split, store.out_dir, len(ids), computed, n_skipped, tuple(failures), merged,
                           time.perf_counter() - t0, _metric_medians(results))
    atomic_write_json(store.out_dir / "summary.json", summary.to_json())
    return summary


def _metric_medians(results: list[ItemResult]) -> dict[str, float]:
    if not results:
        return {}
    common = set.intersection(*(set(r.metrics) for r in results))
    return {k: statistics.median(r.metrics[k] for r in results) for k in sorted(common)}


def config_fingerprint(cfg) -> str:
    """A stable hash of a configuration dataclass (its fields as JSON), to tell stale results apart."""
    import dataclasses
    import hashlib

    value = dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else cfg
    text = json.dumps(value, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
