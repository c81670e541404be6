"""End-to-end fits on noise-free synthetic clips: accuracy, model and solver agreement, edge cases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forceopt.errors import ForceoptError
from forceopt.fit import FitConfig, fit_sequence
from forceopt.metrics import cone_violation
from forceopt.objects.surface import inward_normals
from tests.fit.synthetic import make_sequence


@pytest.fixture(scope="module")
def seq3():
    return make_sequence(3)


@pytest.fixture(scope="module")
def fit3(seq3):
    return fit_sequence(seq3, FitConfig())


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("seed", [0, 3])
def test_noise_free_fit_reproduces_keypoints_and_net_force(seed, seq3, fit3):
    seq = seq3 if seed == 3 else make_sequence(seed)
    r = fit3 if seed == 3 else fit_sequence(seq, FitConfig())
    assert r.status in ("converged", "max_iter"), r.message
    assert r.kp_error_px <= 0.5
    assert r.kp_error_init_px > r.kp_error_px  # the optimisation does something the init cannot
    assert r.ground_truth.net_force_rel_error <= 0.02
    assert r.ground_truth.rotation_error < 1e-6
    # every finger pushes, inside its cone to the penalty's tolerance: the default smoothness prior (its
    # weight follows the data's scales) leaves a few mN outside, ~0.1 % of the object's weight
    assert r.cone_violation_N < 1e-2
    assert r.forces.shape == (seq.n_frames - 1, 5, 3)


def test_casadi_model_and_fd_pybullet_reach_the_same_forces():
    """Same residuals (the physics agree to 1e-12), Jacobians exact vs central differences: the same
    optimum, once both converge tightly (tol 1e-12; at the default 1e-8 they stop ~1e-3 apart along
    the prior-only directions). A 6-frame clip keeps the FD-PyBullet solve short."""
    seq = make_sequence(3, n_frames=6)
    # a well-conditioned split; without the refinement, the solve alone is compared
    cfg = {"tol": 1e-12, "max_iter": 200, "prior": "minnorm", "w_magnitude": 1e-8, "refine": False}
    r_rep = fit_sequence(seq, FitConfig(sim="casadi", **cfg))
    r_pb = fit_sequence(seq, FitConfig(sim="pybullet", **cfg))
    assert r_rep.status == r_pb.status == "converged"
    assert _rel(r_pb.forces, r_rep.forces) <= 1e-3


def test_casadi_and_scipy_agree(seq3, fit3):
    """Both solve the same objective (IPOPT with the exact cone as constraints, least_squares with
    the penalty); they agree to their (loose, 1e-8 on the cost) tolerances."""
    same = dict(prior="minnorm", w_magnitude=1e-5)
    r = fit_sequence(seq3, FitConfig(solver="casadi", **same))
    ref = fit_sequence(seq3, FitConfig(refine=False, **same))  # the same objective (IPOPT does not refine)
    assert r.status == "converged", r.message
    assert _rel(r.forces, ref.forces) <= 0.05
    assert abs(r.ground_truth.net_force_rel_error - ref.ground_truth.net_force_rel_error) <= 0.01
    with pytest.raises(ForceoptError, match="solver casadi: needs explicit prior weights"):
        FitConfig(solver="casadi")  # at the data-driven defaults it would not match: refused
    normals = inward_normals(seq3.object, seq3.contacts)
    assert cone_violation(r.forces, normals, r.states[:-1, 3:7], 0.8) < 1e-3


def test_all_invisible_sequence_is_an_error(seq3):
    vis = np.zeros_like(seq3.visible)
    bad = dataclasses.replace(seq3, visible=vis, keypoints_px=np.full_like(seq3.keypoints_px, np.nan))
    with pytest.raises(ForceoptError, match="no keypoint is visible"):
        fit_sequence(bad, FitConfig())


def test_frames_with_few_keypoints_are_fitted():
    """Frames 3 and 6 show 2 and 0 keypoints: they add fewer residuals; the dynamics carry the fit."""
    invisible = np.zeros((10, 10), bool)
    invisible[3, 2:] = True
    invisible[6, :] = True
    seq = make_sequence(3, invisible=invisible)
    r = fit_sequence(seq, FitConfig())
    assert r.status in ("converged", "max_iter")
    assert r.kp_error_px <= 0.5
    assert np.isnan(r.kp_errors_px[6]).all() and np.isfinite(r.keypoints_px[6]).all()


def test_unknown_config_values_are_one_line_errors():
    with pytest.raises(ForceoptError, match="choose one of"):
        FitConfig(solver="adam")
    with pytest.raises(ForceoptError, match="unknown keys"):
        FitConfig.from_dict({"solver": "scipy", "learning_rate": 1.0})
    with pytest.raises(ForceoptError, match="choose one of casadi, pybullet"):
        FitConfig(sim="torch")
    with pytest.raises(ForceoptError, match="smooth_frame: expected one of world, body"):
        FitConfig(smooth_frame="object")


def test_the_frame_model_is_named_as_its_sim_backend():
    """One name per model: the fit's exact model is forceopt.sim's "casadi" backend; configs written
    before the rename ("replica") still read back as it."""
    assert FitConfig().sim == "casadi"
    assert FitConfig(sim="replica").sim == "casadi"
    assert FitConfig.from_dict({**FitConfig().to_dict(), "sim": "replica"}).sim == "casadi"


def test_fit_contacts_ends_on_the_surface_and_reproduces_the_motion():
    """Contacts start 6 mm off the true ones (along the surface). Motion fixes only the net wrench,
    so the true contacts are not recoverable from it (DESIGN.md §7); what must hold: the fitted
    contacts lie on the mesh, stay near their start (the anchor; here the start already explains the
    motion, so they barely move), the motion is reproduced and every finger pushes inside its cone at
    its final contact."""
    from forceopt.objects.surface import closest_surface_points

    seq = make_sequence(3, n_frames=6)
    rng = np.random.default_rng(0)
    start = closest_surface_points(seq.object, seq.contacts + rng.normal(0, 0.006, seq.contacts.shape)).points
    moved = dataclasses.replace(seq, contacts=start)
    r = fit_sequence(moved, FitConfig(fit_contacts=True))
    assert r.status in ("converged", "max_iter"), r.message
    on_surface = closest_surface_points(seq.object, r.contacts)
    assert on_surface.distances.max() < 1e-6
    assert np.linalg.norm(r.contacts - start, axis=-1).max() < 0.02
    assert r.kp_error_px <= 0.5
    assert r.ground_truth.net_force_rel_error <= 0.02
    assert cone_violation(r.forces, on_surface.normals, r.states[:-1, 3:7], 0.8) < 1e-3


def test_a_reference_split_steers_the_unobservable_part_only(seq3, fit3):
    """With the true forces as the minimum-norm prior's reference the per-finger split follows them;
    the net wrench (observable) is reproduced either way. A reference of the wrong shape is an error."""
    r = fit_sequence(seq3, FitConfig(prior="minnorm"), force_reference=seq3.gt_forces)  # only it pulls
    assert r.kp_error_px <= 0.5
    assert r.ground_truth.net_force_rel_error <= 0.02
    assert r.ground_truth.contact_force_rel_error < 0.1 * fit3.ground_truth.contact_force_rel_error
    assert r.force_reference is not None and fit3.force_reference is None  # the record says which
    with pytest.raises(ForceoptError, match="force_reference: expected"):
        fit_sequence(seq3, FitConfig(), force_reference=seq3.gt_forces[:-1])


def test_a_capped_warm_start_still_reaches_the_answer(seq3):
    """The batch setting caps each warm-start window (``warm_max_iter``): the windows only start the
    full solve, which still reproduces the clean motion; a cap below 1 is a one-line error."""
    r = fit_sequence(seq3, FitConfig(warm_max_iter=1))
    assert r.kp_error_px <= 0.5
    assert r.ground_truth.net_force_rel_error <= 0.02
    with pytest.raises(ForceoptError, match="warm_max_iter: must be >= 1"):
        FitConfig(warm_max_iter=0)
