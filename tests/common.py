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
