"""Cost terms: residual Jacobians against central differences (float64), and the projection against
the geometry module's."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.errors import ForceoptError
from forceopt.fit.cone import ComponentForces, world_normals
from forceopt.fit.costs import ConePenalty, ContactAnchor, MagnitudePrior, ReprojectionTerm, SmoothnessPrior
from forceopt.fit.costs.robust import robustify
from forceopt.fit.objective import Objective
from forceopt.fit.trajectory import simulate
from forceopt.fit.variables import PhysicalParams, VariableLayout
from forceopt.geometry.projection import state_to_keypoints_px
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.objects.surface import inward_normals
from forceopt.sim import SimConfig, make_simulator
from tests.common import assert_close, rng
from tests.fit.conftest import central_jacobian


@pytest.mark.parametrize("loss", ["soft_l1", "huber", "cauchy", "l2"])
def test_robust_residual_jacobian(loss):
    e = rng(1).normal(0, 6.0, (40, 2))  # errors across the robust scale (5 px)
    _, J = robustify(e, loss, 5.0)
    for i in range(len(e)):
        num = central_jacobian(lambda x: robustify(x[None], loss, 5.0)[0][0], e[i])
        assert_close(J[i], num, atol=1e-6, what=f"{loss} row {i}")


@pytest.mark.parametrize("loss", ["soft_l1", "huber"])
def test_robust_cost_is_the_loss(loss):
    """½‖r‖² = ½ρ(z): quadratic below the scale, growing linearly (in ‖e‖) above it."""
    e = np.array([[0.1, 0.0], [300.0, 400.0]])
    r, _ = robustify(e, loss, 5.0)
    cost = 0.5 * (r**2).sum(1)
    assert cost[0] == pytest.approx(0.5 * 0.01, rel=1e-3)
    assert cost[1] < 0.5 * 500.0**2 / 50  # far below the quadratic loss
    assert cost[1] == pytest.approx(5.0 * 500.0, rel=0.05)  # ≈ δ·‖e‖ for ‖e‖ ≫ δ


def test_cauchy_cost_is_the_loss():
    """Cauchy: ½‖r‖² = ½δ²·log(1 + ‖e‖²/δ²), continuous across the small-u series branch."""
    e = np.array([[0.1, 0.0], [300.0, 400.0], [5.0 * np.sqrt(0.99e-4), 0.0], [5.0 * np.sqrt(1.01e-4), 0.0]])
    r, _ = robustify(e, "cauchy", 5.0)
    z = (e ** 2).sum(1)
    assert_close((r ** 2).sum(1), 25.0 * np.log1p(z / 25.0), rtol=1e-12, what="cauchy ρ")
    assert (r ** 2).sum(1)[1] < 25.0 * 10  # redescending: a 500 px click costs ~ a 10 px error's log


def _objective(seq, terms, fit_velocity=True):
    model = make_simulator("casadi").frame_model(seq.object, SimConfig())
    nw = world_normals(seq.gt_states[:-1, 3:7], inward_normals(seq.object, seq.contacts))
    layout = VariableLayout(ComponentForces(nw, 0.8), seq.contacts, None, seq.state0[7:13], fit_velocity)
    return Objective(model, seq.state0, layout, terms)


def _perturbed_x(objective, seq, seed=2):
    g = rng(seed)
    forces = seq.gt_forces + g.normal(0, 0.3, seq.gt_forces.shape)
    return objective.layout.x_from(forces, seq.state0[7:13] + g.normal(0, 0.02, 6))


def _check_term_jacobian(seq, term, fit_velocity=True):
    obj = _objective(seq, [term], fit_velocity)
    x = _perturbed_x(obj, seq)
    J = obj.jacobian(x)
    num = central_jacobian(lambda z: obj.evaluate(z, jacobian=False).residuals, x)
    assert_close(J, num, atol=1e-5 * max(1.0, np.abs(num).max()), what=term.name)


def test_reprojection_jacobian(box_sequence):
    seq = box_sequence
    term = ReprojectionTerm(seq.camera, seq.object.keypoints, seq.keypoints_px, seq.visible, "soft_l1", 5.0)
    _check_term_jacobian(seq, term)


def test_priors_jacobians(box_sequence):
    for term in (MagnitudePrior(1e-2), SmoothnessPrior(1e-1, "world"), ContactAnchor(10.0, box_sequence.contacts)):
        _check_term_jacobian(box_sequence, term, fit_velocity=False)


def test_body_frame_smoothness_jacobian(box_sequence):
    """The body-frame smoothness depends on the forces and, through the simulated rotations, on the
    whole trajectory (the initial velocity included)."""
    _check_term_jacobian(box_sequence, SmoothnessPrior(1e-1, "body"), fit_velocity=True)


def test_cone_penalty_jacobian(box_sequence):
    """The penalty depends on the forces and, through the normals' rotation, on the trajectory."""
    seq = box_sequence
    term = ConePenalty(1e2, inward_normals(seq.object, seq.contacts), 0.3, width=0.05)
    obj = _objective(seq, [term])
    x = _perturbed_x(obj, seq)
    assert obj.evaluate(x).residuals.max() > 0, "test point must violate some cones"
    _check_term_jacobian(seq, term)


def test_projection_matches_geometry(box_sequence):
    seq = box_sequence
    term = ReprojectionTerm(seq.camera, seq.object.keypoints, seq.keypoints_px, seq.visible)
    assert_close(term.project(seq.gt_states), state_to_keypoints_px(seq.gt_states, seq.object.keypoints, seq.camera),
                 atol=1e-9, what="projection")


def test_smoothness_zero_on_constant_forces(box_sequence):
    """World frame: zero on constant world forces. Body frame: zero on forces that turn with the body,
    and it charges constant world forces on a turning body for the turn (R_{t+1}ᵀF − R_tᵀF)."""
    from forceopt.fit.trajectory import Trajectory

    seq = box_sequence
    f = np.tile(seq.gt_forces[:1], (9, 1, 1))
    params = PhysicalParams(f, seq.contacts, np.zeros(6))
    assert np.abs(SmoothnessPrior(1.0, "world").evaluate(None, params, False).values).max() == 0.0
    traj = Trajectory(seq.gt_states)
    R = unitquat_to_rotmat(seq.gt_states[:-1, 3:7])
    turning = PhysicalParams(np.einsum("tij,kj->tki", R, seq.gt_forces[0]), seq.contacts, np.zeros(6))
    assert np.abs(SmoothnessPrior(1.0, "body").evaluate(traj, turning, False).values).max() < 1e-12
    body_of_constant = np.einsum("tji,tkj->tki", R, f)  # Rᵀ f per frame
    expected = (body_of_constant[1:] - body_of_constant[:-1]).ravel()
    assert np.abs(expected).max() > 1e-3, "the test trajectory must turn"
    assert_close(SmoothnessPrior(1.0, "body").evaluate(traj, params, False).values, expected, atol=1e-12)
    with pytest.raises(ForceoptError, match="smooth_frame"):
        SmoothnessPrior(1.0, "object")


def test_reprojection_zero_at_truth_and_skips_invisible(box_sequence):
    seq = box_sequence
    vis = seq.visible.copy()
    vis[3, :8] = False  # a frame with only 2 visible keypoints: fewer residuals, still fine
    term = ReprojectionTerm(seq.camera, seq.object.keypoints, seq.keypoints_px, vis)
    model = make_simulator("casadi").frame_model(seq.object, SimConfig())
    traj = simulate(model, seq.state0, PhysicalParams(seq.gt_forces, seq.contacts, seq.state0[7:13]))
    res = term.evaluate(traj, PhysicalParams(seq.gt_forces, seq.contacts, seq.state0[7:13]), False)
    assert res.values.size == 2 * int(vis[1:].sum())
    assert np.abs(res.values).max() < 1e-6
