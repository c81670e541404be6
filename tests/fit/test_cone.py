"""Force parameterisations of the friction cone: validity, Jacobians, round trips."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.fit.cone import ComponentForces, PyramidForces, SmoothConeForces, cone_constraints
from forceopt.geometry.rotations import random_unitquat, unitquat_to_rotmat
from forceopt.wrench import friction_cone_margin
from tests.common import assert_close, rng
from tests.fit.conftest import central_jacobian

MU = 0.7


def _normals(seed=0, T1=3, K=5):
    n = unitquat_to_rotmat(random_unitquat(T1 * K, rng(seed)))[:, :, 2]
    return n.reshape(T1, K, 3)


@pytest.mark.parametrize("cls", [SmoothConeForces, PyramidForces])
def test_every_parameter_gives_a_force_inside_the_cone(cls):
    n = _normals()
    p = cls(n, MU)
    w = rng(1).normal(0, 3, n.shape[:2] + (p.n_vars,))
    if p.nonnegative:
        w = np.abs(w)
    f = p.forces(w)
    assert friction_cone_margin(f, n, MU).min() >= -1e-12


@pytest.mark.parametrize("cls", [SmoothConeForces, PyramidForces, ComponentForces])
def test_force_jacobian(cls):
    n = _normals(2)
    p = cls(n, MU)
    w = np.abs(rng(3).normal(0, 1, n.shape[:2] + (p.n_vars,)))
    J = p.d_forces(w)
    for t in range(n.shape[0]):
        for k in range(n.shape[1]):
            def fk(v, t=t, k=k):
                ww = w.copy()
                ww[t, k] = v
                return p.forces(ww)[t, k]
            assert_close(J[t, k], central_jacobian(fk, w[t, k]), atol=1e-7, what=f"{cls.__name__} {t},{k}")


def test_smooth_cone_round_trip_inside():
    n = _normals(4)
    p = SmoothConeForces(n, MU)
    w = rng(5).normal(0, 1, n.shape[:2] + (3,))
    f = p.forces(w)
    assert_close(p.forces(p.from_forces(f)), f, atol=1e-9, what="round trip")


def test_pyramid_is_inscribed():
    """The pyramid's edges have tangential/normal ratio μ cos(π/m): inside the cone, touching it at
    the faces' middles."""
    n = _normals(6)
    p = PyramidForces(n, MU, sides=6)
    margin = friction_cone_margin(np.moveaxis(p.edges, -1, -2), n[..., None, :], MU)
    assert_close(margin, np.full(margin.shape, MU * (1 - np.cos(np.pi / 6))), atol=1e-12, what="edge margin")


def test_cone_constraints_numpy():
    n = np.array([[0.0, 0.0, 1.0]])
    inside, outside, pulling = [0.5, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, -1.0]
    fn, c = cone_constraints(np.array([inside, outside, pulling]), np.repeat(n, 3, 0), MU)
    assert fn[0] > 0 and c[0] > 0
    assert c[1] < 0
    assert fn[2] < 0
