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
  A retried item's old failure record is removed when the run starts, so an item without any record
  is simply pending.
  A worker process that dies (segfault, OOM kill) breaks joblib's pool: the items still pending are
  resubmitted to a fresh pool up to ``max_pool_restarts`` times, after which they are recorded as
  failed.
- **Backends.** ``loky`` (default), ``ray`` or ``dask``, all through joblib
  (:mod:`forceopt.fit.batch_backends`).
- **Pseudo-labeller** (:func:`run_batch`): the finished record of a sequence holds its pseudo-label
  (authors' format, key = the clip's timestamps joined by "__"); the split's merged file is rebuilt
  from every finished record at the end of each run. A fit whose solver status is "failed" is a
  failure (retried on rerun); "max_iter" is kept as a finished item with its status.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forceopt.data.datasetforce import open_dataset_cached
from forceopt.data.fileio import atomic_write_json, folder_lock
from forceopt.data.pseudo_labels import SEPARATOR as PSEUDO_LABEL_SEPARATOR
from forceopt.errors import ForceoptError
from forceopt.fit.batch_backends import BACKENDS, backend_context
from forceopt.fit.batch_store import BatchStore, ItemFailure, ItemResult, safe_name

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
        n_stale: items redone because their record was made with another configuration.
        failures: items whose last attempt failed (this run, or earlier with ``retry_failed=False``).
        merged_path: the split's merged pseudo-label file (every finished item), or None if none finished.
        seconds: wall time of this run.
        metric_medians: median over finished items of each metric they all report.
        status_counts: finished items per task status (e.g. {"converged": 28, "max_iter": 2}).
        item_seconds_total: sum over finished items (this run's and resumed ones) of their own
            ``seconds`` metric, s: the split's compute cost, which divided by a worker count
            extrapolates the wall time on a cluster (0 when the items report no time).
    """

    split: str
    out_dir: Path
    n_items: int
    n_computed: int
    n_skipped: int
    n_stale: int
    failures: tuple[ItemFailure, ...]
    merged_path: Path | None
    seconds: float
    metric_medians: dict[str, float]
    status_counts: dict[str, int]
    item_seconds_total: float = 0.0
    verdict_counts: dict[str, int] = dataclasses.field(default_factory=dict)

    @property
    def n_failed(self) -> int:
        return len(self.failures)

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_json(self) -> dict:
        return {
            "split": self.split, "out_dir": str(self.out_dir), "n_items": self.n_items,
            "n_computed": self.n_computed, "n_skipped": self.n_skipped, "n_stale": self.n_stale,
            "n_failed": self.n_failed,
            "failures": [{"item_id": f.item_id, "error_type": f.error_type, "reason": f.reason}
                         for f in self.failures],
            "merged_path": None if self.merged_path is None else str(self.merged_path),
            "seconds": self.seconds, "metric_medians": self.metric_medians,
            "status_counts": self.status_counts, "item_seconds_total": self.item_seconds_total,
            "verdict_counts": self.verdict_counts,
        }

    def format(self) -> str:
        """A few human-readable lines: counts, then one line per failure."""
        lines = [f"{self.split}: {self.n_items} items, {self.n_computed} computed, {self.n_skipped} resumed, "
                 f"{self.n_failed} failed in {self.seconds:.1f} s"
                 + (f"; {self.n_stale} redone: made with another configuration" if self.n_stale else "")
                 + (f" (finished: {', '.join(f'{n} {k}' for k, n in self.status_counts.items())})"
                    if self.status_counts else "")
                 + (f"; verdicts: {', '.join(f'{n} {k}' for k, n in self.verdict_counts.items())}"
                    if self.verdict_counts else "")
                 + (f"; merged pseudo-labels: {self.merged_path}" if self.merged_path else "")
                 + (f"; the finished items' own time sums to {self.item_seconds_total:.0f} s"
                    if self.item_seconds_total else "")]
        lines += [f"  failed {f.item_id}: {f.error_type}: {f.reason}" for f in self.failures]
        return "\n".join(lines)


@dataclass(frozen=True)
class _Outcome:
    """What a worker sends back: small, so that results stay on disk and not in the parent."""

    item_id: str
    ok: bool


WATCH_THREAD = "forceopt-parent-watch"
WATCH_PERIOD_S = 0.5


def _exit_with_parent(parent_pid: int | None) -> None:
    """In a worker process forked by ``parent_pid`` (loky's are children of the batch process), start
    once a daemon thread that ends the process as soon as that parent is gone: a killed batch must not
    leave its workers fitting for minutes. Not for the batch process itself (jobs=1), nor for
    ray/dask workers, whose parent is their own daemon."""
    import os
    import threading

    if parent_pid is None or os.getpid() == parent_pid or os.getppid() != parent_pid:
        return
    if any(t.name == WATCH_THREAD for t in threading.enumerate()):
        return

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(WATCH_PERIOD_S)
        os._exit(1)  # the parent died (re-parented): no cleanup to do, records are atomic

    threading.Thread(target=watch, name=WATCH_THREAD, daemon=True).start()


def _run_one(task: TaskFn, store: BatchStore, item_id: str, parent_pid: int | None = None) -> _Outcome:
    """Run one item in a worker and record its result or failure atomically (never raises on task errors)."""
    _exit_with_parent(parent_pid)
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
    Raises ForceoptError when another run holds the folder (:func:`forceopt.data.fileio.folder_lock`).
    """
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
    # one run per folder: a second batch into it stops with one line instead of redoing every item beside
    # the first (the OS releases the lock when a run dies, so a killed one never leaves it stuck)
    with folder_lock(store.out_dir, "batch folder", "wait for it to finish or choose another --out"):
        return _run_locked(ids, task, store, split, jobs, backend, address, retry_failed, max_pool_restarts,
                           progress, t0)


def _run_locked(ids, task, store, split, jobs, backend, address, retry_failed, max_pool_restarts, progress,
                t0) -> BatchSummary:
    import os

    from joblib import Parallel, delayed
    from joblib.externals.loky.process_executor import TerminatedWorkerError
    from tqdm import tqdm

    parent_pid = os.getpid() if backend == "loky" else None
    store.clean_stale_temps()

    done = {i for i in ids if store.read_result(i) is not None}
    old_failed = {i for i in ids if i not in done and store.read_failure(i) is not None}
    todo = [i for i in ids if i not in done and (retry_failed or i not in old_failed)]
    n_stale = sum(store.is_stale(i) for i in todo)
    for i in todo:  # a retried item's old failure is void; no record while it runs means "pending"
        store.error_path(i).unlink(missing_ok=True)
    n_skipped = len(done)

    bar = tqdm(total=len(ids), initial=n_skipped, desc=f"fit {split}", unit="seq", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    n_failed_now = 0
    try:
        if todo:
            with backend_context(backend, jobs, address) as return_as:
                pending = list(todo)
                for attempt in range(max_pool_restarts + 1):
                    try:
                        # chunks only where joblib cannot stream results (ray): the bar moves per chunk
                        size = len(pending) if return_as != "list" else max(1, 4 * abs(jobs))
                        for chunk in _chunks(pending, size):
                            outs = Parallel(n_jobs=jobs, batch_size=1, return_as=return_as)(
                                delayed(_run_one)(task, store, i, parent_pid) for i in chunk)
                            for out in outs:
                                n_failed_now += not out.ok
                                bar.update(1)
                                bar.set_postfix(failed=n_failed_now, refresh=False)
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
    summary = BatchSummary(split, store.out_dir, len(ids), computed, n_skipped, n_stale, tuple(failures), merged,
                           time.perf_counter() - t0, _metric_medians(results),
                           dict(sorted(Counter(r.status for r in results).items())),
                           float(sum(r.metrics.get("seconds", 0.0) for r in results)),
                           dict(sorted(Counter(r.verdict for r in results if r.verdict).items())))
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


# ---------------------------------------------------------------------------------------------- fit
def _scalar_metrics(result) -> dict[str, float]:
    """The finite real-valued scalar fields of a (dataclass) result or its ``metrics``, by name."""
    import dataclasses
    import numbers

    src = getattr(result, "metrics", result)
    items = (dataclasses.asdict(src).items() if dataclasses.is_dataclass(src)
             else dict(src).items() if isinstance(src, dict) else ())
    return {k: float(v) for k, v in items
            if isinstance(v, numbers.Real) and not isinstance(v, bool) and np.isfinite(v)}


class FitFailed(RuntimeError):
    """The solver of one sequence reported failure (recorded; the batch goes on)."""


@dataclass(frozen=True)
class FitTask:
    """The pseudo-labeller's per-sequence task (picklable): load, fit, write outputs, pseudo-label.

    Attributes:
        data_root: DatasetForce dataset folder.
        cfg: the fit configuration (a FitConfig).
        out_dir: batch folder; each sequence's files go to ``<out_dir>/sequences/<sequence>/``.
        write_outputs: also write the per-sequence files (``write_fit_outputs``), not only the record.
        fit_fn, write_fn: ``fit_sequence`` and ``write_fit_outputs`` (None: forceopt.fit's own);
            module-level functions, so that the task stays picklable. ``write_fn(result, dir, media=)``
            gets the clip's frames and ground truth (:func:`forceopt.data.show.clip_media`), the same
            drawing path as the single fit's.
    """

    data_root: str
    cfg: object
    out_dir: str
    write_outputs: bool = True
    fit_fn: Callable | None = None
    write_fn: Callable | None = None
    fps: int | None = None
    strict: bool = False

    def __call__(self, sequence_id: str) -> ItemResult:
        fit_fn, write_fn = self.fit_fn, self.write_fn
        if fit_fn is None or write_fn is None:
            from forceopt.fit import fit_sequence, write_fit_outputs

            fit_fn, write_fn = fit_fn or fit_sequence, write_fn or write_fit_outputs
        ds = open_dataset_cached(self.data_root, self.fps, self.strict)
        seq = ds.load(sequence_id)
        result = fit_fn(seq, self.cfg)
        status = str(getattr(result, "status", "unknown"))
        if self.write_outputs:  # a failed fit's files too: they say how it failed
            from forceopt.data.show import clip_media

            write_fn(result, Path(self.out_dir) / "sequences" / safe_name(sequence_id), media=clip_media(ds, seq))
        if status == "failed":
            raise FitFailed(f"solver failed: {getattr(result, 'message', '') or 'no message'}")
        forces = np.asarray(result.forces, dtype=float)           # (T-1, 5, 3) N, world frame
        times = tuple(getattr(result, "timestamps", ()) or seq.timestamps)
        labels = {PSEUDO_LABEL_SEPARATOR.join(times): forces.tolist()}
        verdict = getattr(getattr(result, "verdict", None), "label", "")
        return ItemResult(sequence_id, status, labels, _scalar_metrics(result), verdict)


def run_batch(
    data_root: str | Path,
    split: str,
    cfg,
    out_dir: str | Path,
    jobs: int = 1,
    backend: str = "loky",
    *,
    address: str | None = None,
    retry_failed: bool = True,
    write_outputs: bool = True,
    progress: bool = True,
    fit_fn: Callable | None = None,
    write_fn: Callable | None = None,
    fps: int | None = None,
    strict: bool = False,
    only: Iterable[str] | None = None,
    limit: int | None = None,
) -> BatchSummary:
    """Pseudo-label every sequence of ``split`` (``forceopt fit --split S --jobs N``), resumably.

    Args:
        data_root: DatasetForce dataset folder.
        split: "train", "val" or "test".
        cfg: FitConfig of every fit; its fingerprint decides which earlier records are reused.
        out_dir: batch folder (layout: :mod:`forceopt.fit.batch_store`; per-sequence fit outputs under
            ``sequences/``); the merged labels are ``<out_dir>/pseudo_labels_<split>.json``.
        jobs, backend, address, retry_failed, progress: as in :func:`run_items`.
        write_outputs: write each sequence's fit files, not only its record.
        fit_fn, write_fn: replace ``fit_sequence`` / ``write_fit_outputs`` (tests, custom fitters).
        fps, strict: the reader's (:class:`~forceopt.data.datasetforce.DatasetForce`).
        only: fit only these ids (in this order; each must be in the split); limit: the first N ids.
    """
    root = Path(data_root).resolve()
    ids = open_dataset_cached(str(root), fps, strict).sequence_ids(split)
    if not ids:
        raise ForceoptError(f"split: no sequences in {split!r} of {root}")
    if only is not None:
        wanted = list(dict.fromkeys(only))
        unknown = [i for i in wanted if i not in set(ids)]
        if unknown:
            raise ForceoptError(f"ids: {len(unknown)} not in split {split!r} of {root} (first: {unknown[0]!r})")
        ids = wanted
    if limit is not None:
        if limit < 1:
            raise ForceoptError(f"limit: must be >= 1, got {limit}")
        ids = ids[:limit]
    task = FitTask(str(root), cfg, str(Path(out_dir).resolve()), write_outputs, fit_fn, write_fn, fps, strict)
    return run_items(ids, task, out_dir, split=split, jobs=jobs, backend=backend, address=address,
                     fingerprint=config_fingerprint(cfg), retry_failed=retry_failed, progress=progress)
