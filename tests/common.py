"""Shared test helpers: closeness with a report of the worst element, seeded generators."""

from __future__ import annotations

import numpy as np


def to_numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=float)


def assert_close(actual, expected, atol: float = 0.0, rtol: float = 0.0, what: str = "") -> None:
    """Assert |actual - expected| <= atol + rtol·|expected| elementwise; on failure name the worst element."""
    a, e = to_numpy(actual), to_numpy(expected)
    assert a.shape == e.shape, f"{what} shape {a.shape} != {e.shape}"
    err = np.abs(a - e)
    tol = atol + rtol * np.abs(e)
    bad = ~(err <= tol)
    if bad.any():
        excess = np.where(bad, err - tol, -np.inf)
        idx = np.unravel_index(int(np.argmax(excess)), a.shape)
        raise AssertionError(
            f"{what} not close: {int(bad.sum())}/{a.size} elements out of tolerance; worst at {idx}: "
            f"actual={a[idx]!r} expected={e[idx]!r} |diff|={err[idx]:.3e} tol={tol[idx]:.3e}"
        )


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def quat_sign_aligned(actual, expected) -> np.ndarray:
    """``actual`` states (..., 13) with each quaternion (entries 3:7) flipped to the hemisphere of the
    matching one in ``expected`` (q and -q are the same rotation)."""
    a, e = to_numpy(actual).copy(), to_numpy(expected)
    dot = (a[..., 3:7] * e[..., 3:7]).sum(-1, keepdims=True)
    a[..., 3:7] *= np.where(dot < 0, -1.0, 1.0)
    return a


def assert_states_close(actual, expected, atol: float = 0.0, rtol: float = 0.0, what: str = "") -> None:
    """assert_close for (..., 13) states, comparing quaternions up to sign."""
    assert_close(quat_sign_aligned(actual, expected), expected, atol, rtol, what)


def sigkill_once_records_exist(cmd: list[str], records_dir, at_least: int, timeout_s: float = 120.0,
                               **popen_kw) -> None:
    """Start ``cmd`` in its own session and SIGKILL its whole process group (workers included, as when
    a job is killed) once ``records_dir`` holds ``at_least`` ``*.json`` records; assert it was killed,
    not finished."""
    import os
    import signal
    import subprocess
    import time
    from pathlib import Path

    records_dir = Path(records_dir)
    proc = subprocess.Popen(cmd, start_new_session=True, **popen_kw)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if records_dir.exists() and len(list(records_dir.glob("*.json"))) >= at_least:
            break
        time.sleep(0.05)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the batch finished before it could be killed"
