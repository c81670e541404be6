"""Frame models of the fit: the CasADi replica against PyBullet and the torch replica (states and
Jacobians), and the chained trajectory Jacobian against central differences."""

from __future__ import annotations

import numpy as np

from forceopt.fit.trajectory import simulate
from forceopt.fit.variables import PhysicalParams
from forceopt.geometry.rotations import quat_canonical
from forceopt.sim import make_simulator
from forceopt.sim.base import SimConfig
from forceopt.sim.finite_diff import frame_jacobian
from tests.common import assert_close, rng
from tests.fit.conftest import central_jacobian
from tests.fit.synthetic import box_object


def _random_frame(seed):
    g = rng(seed)
    q = g.normal(size=4)
    state = np.concatenate([[0.02, -0.03, 0.6], q / np.linalg.norm(q), g.normal(0, 0.2, 3), g.normal(0, 2.0, 3)])
    return state, g.normal(0, 2.0, (5, 3)), g.normal(0, 0.04, (5, 3))


def _canon(states):
    s = np.array(states, float)
    s[..., 3:7] = quat_canonical(s[..., 3:7])
    return s


def test_rollout_matches_pybullet_and_torch_replica():
    obj, cfg = box_object(), SimConfig()
    state, _, contacts = _random_frame(0)
    forces = rng(1).normal(0, 2.0, (12, 5, 3))
    ours = simulate(make_simulator("casadi").frame_model(obj, cfg), state, PhysicalParams(forces, contacts, state[7:])).states
    for name in ("pybullet", "torch"):
        ref = make_simulator(name).rollout_object(obj, state, forces, contacts, cfg)
        assert_close(_canon(ours), _canon(ref), atol=1e-9, what=name)


def test_frame_jacobians_match_torch_autograd():
    obj, cfg = box_object(), SimConfig()
    state, forces, contacts = _random_frame(3)
    lin = make_simulator("casadi").frame_model(obj, cfg).linearise(state, forces, contacts)
    ref = frame_jacobian(make_simulator("torch"), obj, state, forces, contacts, cfg)
    for field in ("next_state", "d_state", "d_force", "d_contact"):
        assert_close(getattr(lin, field), getattr(ref, field), atol=1e-8, rtol=1e-8, what=field)


def test_fd_pybullet_model_matches_exact_jacobians():
    """The paper's central differences (h = 0.01, 0.05) against the exact CasADi Jacobians."""
    obj, cfg = box_object(), SimConfig()
    state, forces, contacts = _random_frame(4)
    exact = make_simulator("casadi").frame_model(obj, cfg).linearise(state, forces, contacts)
    fd = make_simulator("pybullet").frame_model(obj, cfg).linearise(state, forces, contacts)
    assert_close(fd.next_state, exact.next_state, atol=1e-10, what="next_state")
    assert_close(fd.d_force, exact.d_force, atol=1e-6, rtol=1e-6, what="d_force")  # nearly linear in F
    scale = np.abs(exact.d_contact).max()
    assert_close(fd.d_contact, exact.d_contact, atol=5e-3 * scale, what="d_contact")  # h_c = 5 cm


def test_chained_trajectory_jacobian():
    obj, cfg = box_object(), SimConfig()
    state, _, contacts = _random_frame(5)
    forces = rng(6).normal(0, 1.0, (4, 5, 3))
    model = make_simulator("casadi").frame_model(obj, cfg)
    params = PhysicalParams(forces, contacts, state[7:])
    J = simulate(model, state, params, jacobian=True).d_params.reshape(-1, PhysicalParams.size(4))
    num = central_jacobian(
        lambda th: simulate(model, state, PhysicalParams.from_vector(th, 4)).states.ravel(), params.to_vector())
    assert_close(J, num, atol=1e-6, what="d states / d theta")
