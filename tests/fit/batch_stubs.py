"""Stub per-item tasks and a stand-in fitter for the batch tests (importable by loky workers), and a
script entry that runs a slow batch so that a test can SIGKILL it mid-way:

    python -m tests.fit.batch_stubs items N_ITEMS OUT_DIR CALLS_LOG DELAY_S JOBS   # run_items
    python -m tests.fit.batch_stubs fit DATA_ROOT OUT_DIR CALLS_LOG DELAY_S JOBS   # run_batch, train split
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from forceopt.fit.batch import run_items
from forceopt.fit.batch_store import ItemResult


def item_ids(n: int) -> list[str]:
    # a "/" in every id exercises the file-name encoding
    return [f"obj/s{i:02d}" for i in range(n)]


def expected_labels(item_id: str) -> dict[str, list]:
    """The pseudo-labels the stub gives ``item_id``: 10 fake timestamps -> (9, 5, 3) seeded forces."""
    seed = int.from_bytes(item_id.encode(), "little") % (2**32)
    forces = np.random.default_rng(seed).normal(size=(9, 5, 3))
    return {"__".join(f"{item_id}@t{k}" for k in range(10)): forces.tolist()}


def _log_call(path: str, item_id: str) -> None:
    # O_APPEND writes of short lines from several processes do not interleave
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    os.write(fd, f"{item_id} {os.getpid()}\n".encode())
    os.close(fd)


STUB_SECONDS = 0.5  # the time each stub item reports (not its wall time)


@dataclass(frozen=True)
class StubTask:
    """Sleeps ``delay`` s, logs "<item_id> <pid>" to ``calls_log``, then returns or fails on purpose."""

    calls_log: str
    delay: float = 0.0
    fail_ids: frozenset[str] = frozenset()
    crash_ids: frozenset[str] = frozenset()

    def __call__(self, item_id: str) -> ItemResult:
        _log_call(self.calls_log, item_id)
        time.sleep(self.delay)
        if item_id in self.crash_ids:
            os._exit(3)  # a worker dying as on a segfault
        if item_id in self.fail_ids:
            raise RuntimeError(f"solver diverged on {item_id}\n(second line)")
        return ItemResult(item_id, "converged", expected_labels(item_id),
                          {"kp_error_px": len(item_id) * 0.1, "seconds": STUB_SECONDS})


def read_calls(path: str) -> list[str]:
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return [line.split()[0] for line in f if line.strip()]


# --------------------------------------------------------------- a stand-in fitter for run_batch tests
@dataclass(frozen=True)
class StubFitConfig:
    scale: float = 1.0
    fail_ids: tuple[str, ...] = ()
    delay: float = 0.0
    calls_log: str = ""


@dataclass(frozen=True)
class StubFitResult:
    sequence_id: str
    status: str
    forces: np.ndarray      # (T-1, 5, 3)
    kp_error_px: float
    iterations: int


def stub_forces(seq, scale: float) -> np.ndarray:
    """(T-1, 5, 3) forces determined by the sequence's keypoints, so each sequence gets its own."""
    base = np.nan_to_num(seq.keypoints_px[1:, :5, :]).mean(-1, keepdims=True) * 1e-3
    return scale * np.repeat(base, 3, axis=-1)


def stub_fit(seq, cfg: StubFitConfig) -> StubFitResult:
    if cfg.calls_log:
        _log_call(cfg.calls_log, seq.id)
    time.sleep(cfg.delay)
    status = "failed" if seq.id in cfg.fail_ids else "converged"
    return StubFitResult(seq.id, status, stub_forces(seq, cfg.scale), 0.25, 7)


def stub_write(result: StubFitResult, out_dir, media=None) -> None:
    """Writes ``result.txt`` and, in ``media.txt``, what the batch handed over for drawing (the number
    of video frames, or 0, and whether ground truth came with them)."""
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "result.txt").write_text(f"{result.sequence_id} {result.status}\n")
    frames = 0 if media is None or media.images is None else len(media.images)
    truth = media is not None and media.true_forces is not None
    (out / "media.txt").write_text(f"{frames} {truth}\n")


def _main(argv: list[str]) -> None:
    mode, source, out, log, delay, jobs = argv[0], argv[1], argv[2], argv[3], float(argv[4]), int(argv[5])
    if mode == "items":  # source: number of stub items
        run_items(item_ids(int(source)), StubTask(log, delay), out, split="train", jobs=jobs, progress=False)
    else:  # "fit": source is a dataset root, the split is train
        from forceopt.fit.batch import run_batch

        run_batch(source, "train", StubFitConfig(delay=delay, calls_log=log), out, jobs=jobs, progress=False,
                  fit_fn=stub_fit, write_fn=stub_write)


if __name__ == "__main__":
    _main(sys.argv[1:])
