"""The torque matrices: both flavours of the body-frame one against the cross products they encode."""

from __future__ import annotations

import numpy as np
import torch

from forceopt.geometry.kinematics import body_torque_matrices, torque_matrices
from forceopt.geometry.rotations import unitquat_to_rotmat
from tests.common import assert_close, rng


def test_torque_matrices_encode_the_contact_torques():
    gen = rng(3)
    f, c = gen.normal(size=(6, 5, 3)), gen.normal(size=(6, 5, 3))
    q = gen.normal(size=(6, 4))
    rot = unitquat_to_rotmat(q / np.linalg.norm(q, axis=1, keepdims=True))
    world = np.cross(np.einsum("nab,nkb->nka", rot, c), f).sum(1)  # Σ (R c_i) × F_i
    assert_close((torque_matrices(f, c) @ rot.reshape(6, 9, 1))[..., 0], world, atol=1e-14)
    body = np.einsum("nba,nb->na", rot, world)  # Rᵀ τ
    a_np = body_torque_matrices(f, c)
    assert isinstance(a_np, np.ndarray)
    assert_close((a_np @ rot.reshape(6, 9, 1))[..., 0], body, atol=1e-14)
    a_t = body_torque_matrices(torch.from_numpy(f), torch.from_numpy(c))
    assert_close(a_t, a_np, atol=1e-15)
