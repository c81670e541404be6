"""Quaternion utilities: numpy vs torch, round trips, scipy composition, distance, safe gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from forceopt.errors import ForceoptError
from forceopt.geometry import rotations as rot
from forceopt.geometry.safe import safe_norm, safe_normalize
from tests.common import assert_close, rng


def _t(x):
    return torch.as_tensor(x, dtype=torch.float64)


@pytest.fixture
def quats():
    return rot.random_unitquat(64, rng(1))


def test_random_unitquat_unit_canonical_and_seeded(quats):
    assert quats.shape == (64, 4)
    assert_close(np.linalg.norm(quats, axis=-1), np.ones(64), atol=1e-12)
    assert (quats[:, 3] >= 0).all()
    assert_close(rot.random_unitquat(64, rng(1)), quats)
    assert not np.allclose(rot.random_unitquat(64, rng(2)), quats)
    with pytest.raises(ForceoptError, match="rng"):
        rot.random_unitquat(3, 0)


@pytest.mark.parametrize("fn", ["unitquat_to_rotmat", "unitquat_to_rotvec", "quat_conjugate",
                                "quat_normalize", "quat_canonical"])
def test_numpy_and_torch_agree_on_quaternion_inputs(fn, quats):
    q = quats.reshape(4, 16, 4) * np.where(rng(3).random((4, 16, 1)) < 0.5, -1.0, 1.0)
    out_np = getattr(rot, fn)(q)
    out_t = getattr(rot, fn)(_t(q))
    assert out_np.shape == tuple(out_t.shape)
    assert_close(out_t, out_np, atol=1e-12, what=fn)


def test_numpy_and_torch_agree_on_other_inputs(quats):
    R = rot.unitquat_to_rotmat(quats).reshape(8, 8, 3, 3)
    qa, qb = rot.rotmat_to_unitquat(R), rot.rotmat_to_unitquat(_t(R))
    assert_close(rot.quat_distance(qa, qb.numpy()), np.zeros((8, 8)), atol=1e-12)
    v = rng(4).normal(size=(8, 8, 3))
    assert_close(rot.rotvec_to_unitquat(_t(v)), rot.rotvec_to_unitquat(v), atol=1e-12)
    q2 = rot.random_unitquat(64, rng(5)).reshape(8, 8, 4)
    q1 = quats.reshape(8, 8, 4)
    assert_close(rot.quat_multiply(_t(q1), _t(q2)), rot.quat_multiply(q1, q2), atol=1e-12)
    assert_close(rot.quat_distance(_t(q1), _t(q2)), rot.quat_distance(q1, q2), atol=1e-12)


def test_round_trips(quats):
    assert_close(rot.quat_distance(rot.rotmat_to_unitquat(rot.unitquat_to_rotmat(quats)), quats),
                 np.zeros(64), atol=1e-12)
    v = rot.unitquat_to_rotvec(quats)
    assert (np.linalg.norm(v, axis=-1) <= np.pi + 1e-12).all()
    assert_close(rot.quat_canonical(rot.rotvec_to_unitquat(v)), rot.quat_canonical(quats), atol=1e-12)
    R = rot.unitquat_to_rotmat(quats)
    assert_close(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert_close(np.linalg.det(R), np.ones(64), atol=1e-12)


def test_quat_multiply_matches_scipy_composition(quats):
    q2 = rot.random_unitquat(64, rng(6))
    expected = (Rotation.from_quat(quats) * Rotation.from_quat(q2)).as_quat()
    assert_close(rot.quat_distance(rot.quat_multiply(quats, q2), expected), np.zeros(64), atol=1e-12)
    # Hamilton product of non-unit quaternions scales the norms (scipy cannot do this).
    a, b = 2.0 * quats[0], 3.0 * q2[0]
    assert_close(np.linalg.norm(rot.quat_multiply(a, b)), 6.0, rtol=1e-12)
    # broadcast: one quaternion times a batch
    assert rot.quat_multiply(quats[0], q2).shape == (64, 4)
    # conjugate inverts
    ident = rot.quat_multiply(quats, rot.quat_conjugate(quats))
    assert_close(rot.quat_canonical(ident), np.broadcast_to(rot.IDENTITY_QUAT, (64, 4)), atol=1e-12)


def test_quat_apply_matches_scipy(quats):
    v = rng(7).normal(size=(64, 3))
    assert_close(rot.quat_apply(quats, v), Rotation.from_quat(quats).apply(v), atol=1e-12)


def test_quat_distance_properties(quats):
    assert_close(rot.quat_distance(quats, quats), np.zeros(64), atol=1e-12)
    assert_close(rot.quat_distance(quats, -quats), np.zeros(64), atol=1e-12)
    half_turn = rot.rotvec_to_unitquat(np.array([0.0, 0.0, np.pi]))
    assert_close(rot.quat_distance(rot.quat_multiply(half_turn, quats), quats), np.ones(64), atol=1e-12)
    # equals sin²(θ/2) for a relative angle θ
    theta = rng(8).uniform(0, np.pi, 64)
    axis = safe_normalize(rng(9).normal(size=(64, 3)))
    dq = rot.rotvec_to_unitquat(axis * theta[:, None])
    d = rot.quat_distance(rot.quat_multiply(dq, quats), quats)
    assert_close(d, np.sin(theta / 2) ** 2, atol=1e-12)
    assert ((d >= 0) & (d <= 1)).all()


def test_canonical_and_normalize():
    q = np.array([[0.1, 0.2, 0.3, -0.9], [0.0, 0.0, 0.0, 0.0], [3.0, 0.0, 0.0, 4.0]])
    c = rot.quat_canonical(q)
    assert_close(c[0], -q[0])
    n = rot.quat_normalize(q)
    assert_close(n[1], rot.IDENTITY_QUAT)  # the zero quaternion falls back to the identity
    assert_close(n[2], np.array([0.6, 0.0, 0.0, 0.8]), atol=1e-15)


def test_bad_shapes_raise():
    with pytest.raises(ForceoptError, match=r"q: expected shape \(\.\.\., 4\)"):
        rot.unitquat_to_rotmat(np.zeros((2, 3)))
    with pytest.raises(ForceoptError, match="R: expected"):
        rot.rotmat_to_unitquat(np.zeros((2, 4)))


def _grad(fn, x):
    x = _t(x).requires_grad_(True)
    fn(x).sum().backward()
    return x.grad


@pytest.mark.parametrize("fn,x", [
    (safe_norm, np.zeros(4)),
    (lambda x: safe_normalize(x, fallback=[0.0, 0.0, 1.0]), np.zeros(3)),
    (safe_normalize, np.zeros(3)),
    (rot.quat_normalize, np.zeros(4)),
    (rot.quat_normalize, np.array([1e-14, 0.0, 0.0, 0.0])),
    (rot.rotvec_to_unitquat, np.zeros(3)),
    (rot.unitquat_to_rotvec, np.array([0.0, 0.0, 0.0, 1.0])),
    (rot.unitquat_to_rotvec, np.array([0.0, 0.0, 0.0, -1.0])),
    (rot.unitquat_to_rotvec, np.array([1.0, 0.0, 0.0, 0.0])),
    (rot.rotmat_to_unitquat, np.eye(3)),
    (rot.rotmat_to_unitquat, np.diag([1.0, -1.0, -1.0])),
    (lambda q: rot.quat_distance(q, _t([0.0, 0.0, 0.0, 1.0])), np.array([0.0, 0.0, 0.0, 1.0])),
])
def test_gradients_finite_at_singular_points(fn, x):
    g = _grad(fn, x)
    assert torch.isfinite(g).all(), g


def test_quat_normalize_gradient_matches_central_differences():
    q0 = rng(10).normal(size=4)
    q = _t(q0).requires_grad_(True)
    w = _t(rng(11).normal(size=4))
    (rot.quat_normalize(q) * w).sum().backward()
    h, fd = 1e-6, np.zeros(4)
    for i in range(4):
        e = np.eye(4)[i] * h
        fd[i] = ((rot.quat_normalize(q0 + e) - rot.quat_normalize(q0 - e)) @ w.numpy()) / (2 * h)
    assert_close(q.grad, fd, atol=1e-8)
