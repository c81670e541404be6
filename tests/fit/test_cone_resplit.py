"""The refinement's re-split into the friction cones (stages.cones.split_into_cones): with body-frame forces
the motion depends only on each frame's frame-start wrench, so moving the squeeze into the cones leaves
the trajectory exactly as it was; with world-frame forces it does not (hence the pipeline's budget)."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.fit.stages.cones import split_into_cones
from forceopt.fit.trajectory import simulate
from forceopt.fit.variables import PhysicalParams
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.metrics import cone_violation
from forceopt.objects.surface import closest_surface_points
from forceopt.sim import SimConfig, make_simulator
from forceopt.wrench import grasp_matrix
from tests.fit.synthetic import make_sequence

MU = 0.8


def _squeezed(seq, model, normals, size: float = 5.0):
    """The sequence's forces plus a null-space "pull-apart" of ``size`` N per finger that leaves the
    cones: every finger pulling along its outward normal, projected onto null(G_t) at the frame-start
    lever arms of the sequence's own rollout. It exerts no frame-start wrench, and it pulls where a
    finger can only push."""
    T1 = seq.n_frames - 1
    base = simulate(model, seq.state0, PhysicalParams(seq.gt_forces, seq.contacts, seq.state0[7:13])).states
    R = unitquat_to_rotmat(base[:-1, 3:7])
    G = grasp_matrix(np.einsum("tij,kj->tki", R, seq.contacts))  # (T−1, 6, 15)
    P = np.eye(15) - np.linalg.pinv(G) @ G
    pull = -size * np.einsum("tij,kj->tki", R, normals).reshape(T1, 15)
    return seq.gt_forces + np.einsum("tij,tj->ti", P, pull).reshape(T1, 5, 3)


@pytest.mark.parametrize("frame", ["body", "world"])
def test_resplit_moves_the_squeeze_into_the_cones(frame):
    seq = make_sequence(seed=3, n_frames=8)
    model = make_simulator("casadi").frame_model(seq.object, SimConfig(force_frame=frame))
    normals = closest_surface_points(seq.object, seq.contacts).normals
    forces = _squeezed(seq, model, normals)
    out = simulate(model, seq.state0, PhysicalParams(forces, seq.contacts, seq.state0[7:13])).states
    assert cone_violation(forces, normals, out[:-1, 3:7], MU) > 1.0  # the squeeze leaves the cones
    moved = split_into_cones(forces, out, seq.contacts, normals, MU)
    assert moved is not None
    back = simulate(model, seq.state0, PhysicalParams(moved, seq.contacts, seq.state0[7:13])).states
    assert cone_violation(moved, normals, out[:-1, 3:7], MU) < 1e-5  # at the rotations it was split at
    change = float(np.abs(back - out).max())
    if frame == "body":
        assert change < 1e-8  # the frame-start wrench is all the motion sees
    else:
        assert change > 1e-6  # held world forces: the squeeze's torque as the lever arms turn


def test_resplit_is_none_when_no_split_inside_the_cones_exists():
    # all five fingers on the box's +y face, the net force pulling towards +y: fingers there can only
    # push towards −y, so no split inside the cones exerts it
    seq = make_sequence(seed=4, n_frames=5)
    hy = 0.05
    on_top = closest_surface_points(seq.object, np.array([[x, hy, 0.0] for x in (-0.06, -0.03, 0.0, 0.03, 0.06)]))
    states = seq.gt_states
    R = unitquat_to_rotmat(states[:-1, 3:7])
    pull = -5.0 * np.einsum("tij,kj->tki", R, on_top.normals)
    assert split_into_cones(pull, states, on_top.points, on_top.normals, MU) is None


def _sparse_noisy(seed: int = 0):
    """A 5 px world-frame box clip with 4 visible points a frame: its penalty-free rounds end outside the
    cones (1.95 N), so the cone stage runs."""
    g = np.random.default_rng(100 + seed)
    hidden = np.zeros((10, 10), bool)
    for t in range(1, 10):
        hidden[t, g.choice(10, 6, replace=False)] = True
    return make_sequence(seed, noise_px=5.0, invisible=hidden)


@pytest.mark.parametrize("anchor", [True, False])
def test_the_cone_stage_pulls_the_split_towards_the_resplit_not_zero(monkeypatch, anchor):
    """Inside the cones the fingers hold the load by friction, so a minimum-norm pull towards zero is a
    pull on the net force too; the cone stage's solves pull towards the re-split (the fit's frame-start
    wrench inside the cones) instead, unless ``cone_anchor`` is off."""
    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.fit.stages import cones, refine

    resplits, references = [], []
    split, problem = cones.split_into_cones, refine.Problem

    def recorded_split(*args, **kwargs):
        resplits.append(split(*args, **kwargs))
        return resplits[-1]

    class Recorded(problem):
        def __init__(self, seq, cfg, model, force_reference=None, scales=None):
            if cfg.w_cone > 0:  # the cone stage's solves (the rounds before it run without the penalty)
                references.append(force_reference)
            super().__init__(seq, cfg, model, force_reference, scales)

    monkeypatch.setattr(cones, "split_into_cones", recorded_split)
    monkeypatch.setattr(refine, "Problem", Recorded)
    r = fit_sequence(_sparse_noisy(), FitConfig(cone_anchor=anchor))
    assert len(resplits) == 1 and resplits[0] is not None and references  # the cone stage ran
    if anchor:
        assert all(ref is resplits[0] for ref in references)
    else:
        assert all(ref is None for ref in references)
    assert r.cone_violation_N < 0.05


def test_the_result_keeps_the_net_force_the_cone_stage_started_from(monkeypatch):
    """``free_net_force`` is the penalty-free rounds' net force, the one the cone stage's re-split starts
    from (it keeps each frame's wrench), and ``cone_shift`` how far the cone stage moved it: 0 where the
    split needed no moving."""
    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.fit.stages import cones

    starts = []
    split = cones.split_into_cones

    def recorded_split(forces, states, contacts, normals_obj, mu):
        starts.append(forces.sum(1))
        return split(forces, states, contacts, normals_obj, mu)

    monkeypatch.setattr(cones, "split_into_cones", recorded_split)
    r = fit_sequence(_sparse_noisy(), FitConfig())
    assert len(starts) == 1 and r.free_net_force is not None
    np.testing.assert_array_equal(r.free_net_force, starts[0])
    expected = np.linalg.norm(r.forces.sum(1) - starts[0]) / np.linalg.norm(starts[0])
    assert r.cone_shift == pytest.approx(expected, rel=1e-12) and r.cone_shift > 0
    assert r.summary_dict()["cone_shift"] == r.cone_shift

    off = fit_sequence(_sparse_noisy(), FitConfig(w_cone=0.0))  # no cone stage: nothing moved
    assert off.cone_shift == 0.0
    np.testing.assert_array_equal(off.free_net_force, off.forces.sum(1))


@pytest.mark.parametrize("shift, flagged", [(float("nan"), False), (0.0, False), (0.049, False), (0.051, True)])
def test_a_cone_stage_that_moves_the_net_force_is_called_ill_conditioned(shift, flagged):
    """The verdict's bound on the cone stage's shift of the net force (verdict.CONE_SHIFT_MAX, 5 %)."""
    from forceopt.fit.verdict import CONE_SHIFT_MAX, OK, SUSPECT, judge

    assert CONE_SHIFT_MAX == 0.05
    v = judge(solver_failed=False, message="", finite=True, kp_error_px=1.0, kp_error_init_px=5.0,
              residual_rms_px=3.0, sigma_px=3.0, sigma_at_floor=False, visible=np.ones((4, 10), bool),
              forces=np.zeros((3, 5, 3)), weight_N=1.0, cone_violation_N=0.0, cone_shift=shift)
    assert v.label == (SUSPECT if flagged else OK)
    assert any(r.startswith("ill-conditioned: the friction cones moved the net force") for r in v.reasons) == flagged


def test_the_fit_judges_its_own_cone_shift(monkeypatch):
    """fit_sequence hands the verdict the shift its result reports."""
    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.fit.stages import assemble

    seen = []
    judge = assemble.judge

    def recorded(**kwargs):
        seen.append(kwargs["cone_shift"])
        return judge(**kwargs)

    monkeypatch.setattr(assemble, "judge", recorded)
    r = fit_sequence(_sparse_noisy(), FitConfig())
    assert seen == [r.cone_shift] and r.cone_shift > 0
