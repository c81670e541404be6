"""Fixtures of the fit tests: small synthetic sequences with exact ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from tests.fit.synthetic import make_sequence


@pytest.fixture(scope="session")
def box_sequence():
    """Noise-free 10-frame box clip (seed 0)."""
    return make_sequence(0)


@pytest.fixture(scope="session")
def micro_dataset(tmp_path_factory):
    """The synthetic generator's ``micro`` preset, noise off (a DatasetForce folder)."""
    from forceopt.data.synth import generate

    return generate("micro", 0, tmp_path_factory.mktemp("micro"), progress=False, noise_px=0.0)


def central_jacobian(fun, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """(m, n) central differences of fun: (n,) -> (m,)."""
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=1)
