"""The verdict (forceopt.fit.verdict): its diagnostics, and which of them make a fit suspect — those that
predict a large net-force error on the noisy benchmark rows (results/fit_verdict.md); the others are notes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forceopt.fit.evidence import LAMBDA_GRID
from forceopt.fit.scales import SIGMA_PRIOR_MIN_PX
from forceopt.fit.verdict import (LAMBDA_SMOOTH_MIN, OK, SUSPECT, Diagnostics, decide, diagnose, judge,
                                  residual_lag1)

T, N = 10, 10


def _inputs(**over) -> dict:
    """judge()'s arguments for a clean-looking noisy fit (σ̂ 3 px, λ at the top of the grid), overridden."""
    kw = dict(solver_failed=False, message="", finite=True, kp_error_px=4.0, kp_error_init_px=20.0,
              residual_rms_px=3.0, sigma_px=3.0, sigma_at_floor=False, visible=np.ones((T, N), bool),
              forces=np.full((T - 1, 5, 3), 0.5), weight_N=2.0, cone_violation_N=0.0, n_outliers=0,
              n_annotations=T * N, lambda_smooth=float(LAMBDA_GRID[-1]), evidence_sigma_px=3.0)
    kw.update(over)
    return kw


def test_a_plain_noisy_fit_is_ok():
    v = judge(**_inputs())
    assert v.label == OK and v.reasons == () and v.notes == ()


@pytest.mark.parametrize("lam, sigma, flagged", [
    (float(LAMBDA_GRID[-1]), 3.0, False),        # at the grid's top: the forces are as smooth as allowed
    (LAMBDA_SMOOTH_MIN * 1.01, 3.0, False),
    (LAMBDA_SMOOTH_MIN * 0.99, 3.0, True),       # the data asked for forces that change within the clip
    (1e3, 5.0, True),
    (1e3, 0.25, False),                          # σ̂ from a clean clip's tracks: the fit is near exact
    (float("nan"), 3.0, False),                  # no evidence (fixed λ): no test
])
def test_a_rough_smoothness_choice_on_noisy_keypoints_is_suspect(lam, sigma, flagged):
    v = judge(**_inputs(lambda_smooth=lam, sigma_px=sigma, residual_rms_px=sigma))
    assert (v.label == SUSPECT) == flagged
    assert any(r.startswith("the evidence chose a smoothness λ") for r in v.reasons) == flagged


def test_the_lambda_threshold_lies_inside_the_grid():
    assert LAMBDA_GRID[0] < LAMBDA_SMOOTH_MIN < LAMBDA_GRID[-1] and SIGMA_PRIOR_MIN_PX == 0.5


@pytest.mark.parametrize("sigma, flagged", [(3.0, True), (0.27, False), (1e-3, False)])
def test_a_residual_far_below_the_noise_is_suspect_only_on_noisy_annotations(sigma, flagged):
    """On a clean clip (σ̂ at its floor, or from tracks at a few tenths of a px) an exact fit is right."""
    v = judge(**_inputs(sigma_px=sigma, sigma_at_floor=sigma == 1e-3, residual_rms_px=1e-7))
    assert any("fitting the noise" in r for r in v.reasons) == flagged and (v.label == SUSPECT) == flagged


def test_few_keypoints_and_a_cone_violation_are_notes_not_reasons():
    """Neither predicts a large net-force error on the benchmark (results/fit_verdict.md), so they are
    reported without making the fit suspect."""
    vis = np.ones((T, N), bool)
    vis[4, 2:] = False
    v = judge(**_inputs(visible=vis, cone_violation_N=0.5))
    assert v.label == OK and v.reasons == ()
    assert any("fewer than 3 visible keypoints (first: frame 4)" in n for n in v.notes)
    assert any(n.startswith("friction-cone violation 0.5 N") for n in v.notes)


@pytest.mark.parametrize("over, words", [
    (dict(kp_error_px=25.0), "not below the initialisation's"),
    (dict(residual_rms_px=12.0), "above 3× the estimated noise"),
    (dict(forces=np.full((T - 1, 5, 3), 40.0)), "above 20× the object's weight"),
    (dict(cone_shift=0.06), "ill-conditioned"),
])
def test_the_checks_that_stay_reasons(over, words):
    v = judge(**_inputs(**over))
    assert v.label == SUSPECT and any(words in r for r in v.reasons), v.reasons


@pytest.mark.parametrize("over, words", [
    (dict(n_outliers=20), "20 of 100 annotations set aside"),
    (dict(sigma_estimated=False), "not measurable"),
])
def test_outliers_and_an_assumed_noise_are_notes(over, words):
    """On the benchmark their clips' net-force errors are about half their rows' medians."""
    v = judge(**_inputs(**over))
    assert v.label == OK and any(words in n for n in v.notes), v.notes


def test_failed_fits_carry_no_diagnostics():
    v = judge(**_inputs(solver_failed=True, message="boom"))
    assert v.label == "failed" and v.diagnostics is None


def test_the_diagnostics_round_trip_through_json_to_the_same_verdict():
    """The benchmark's records carry the diagnostics: re-deciding them offline gives the fit's own verdict."""
    vis = np.ones((T, N), bool)
    vis[3, 1:] = False
    kw = _inputs(visible=vis, lambda_smooth=2e3, cone_violation_N=0.3, status="max_iter",
                 net_force_cov=np.tile(np.eye(3) * 0.01, (T - 1, 1, 1)))
    v = judge(**kw)
    d = Diagnostics.from_dict(json.loads(json.dumps(v.diagnostics.to_dict())))
    assert d.to_dict() == v.diagnostics.to_dict()  # NaN ≠ NaN: compared as JSON
    again = decide(d)
    assert (again.label, again.reasons, again.notes) == (v.label, v.reasons, v.notes)
    assert v.label == SUSPECT and v.diagnostics.capped


def test_the_diagnostics_values():
    forces = np.zeros((T - 1, 5, 3))
    forces[..., 2] = 1.0  # net force (0, 0, 5) N every frame
    cov = np.tile(np.diag([0.5, 0.5, 1.5]), (T - 1, 1, 1))  # trace 2.5 N² a frame
    d = diagnose(kp_error_px=2.0, kp_error_init_px=8.0, residual_rms_px=1.5, sigma_px=3.0,
                 sigma_at_floor=False,
                 visible=np.ones((T, N), bool), forces=forces, weight_N=2.0, cone_violation_N=0.1,
                 net_force_cov=cov, lambda_smooth=float(LAMBDA_GRID[0]), evidence_sigma_px=6.0,
                 residual_px=np.full((T, N, 2), 3.0))
    assert d.kp_gain == 0.25 and d.residual_ratio == 0.5 and d.evidence_sigma_ratio == 2.0
    assert np.isclose(d.net_force_rel_std, np.sqrt(2.5 * (T - 1)) / (5.0 * np.sqrt(T - 1)))
    assert d.lambda_edge == -1 and np.isclose(d.cone_violation_mg, 0.05) and np.isclose(d.max_force_mg, 0.5)
    assert d.residual_max_ratio == 1.0 and d.residual_lag1 == 1.0  # a constant offset: fully correlated


def test_residual_lag1_is_near_zero_for_white_noise_and_skips_hidden_pairs():
    rng = np.random.default_rng(0)
    vis = rng.random((60, N)) > 0.2
    assert abs(residual_lag1(rng.normal(0, 3, (60, N, 2)), vis)) < 0.1
    slow = np.cumsum(rng.normal(0, 1, (60, N, 2)), axis=0)  # a drift the fit does not follow
    assert residual_lag1(slow, vis) > 0.8
    assert np.isnan(residual_lag1(np.ones((3, N, 2)), np.eye(3, N, dtype=bool)))


def test_the_benchmark_counts_the_few_keypoint_note_from_the_diagnostics():
    from forceopt.bench.fit import few_keypoints_noted
    from forceopt.fit.verdict import Diagnostics, decide

    for n_few in (0, 2):
        d = Diagnostics(kp_gain=0.1, residual_ratio=1.0, sigma_px=3.0, residual_rms_px=3.0, lambda_smooth=1e7,
                        n_few_frames=n_few, first_few_frame=3 if n_few else -1, weight_N=5.0)
        noted = any("visible keypoints" in n for n in decide(d).notes)
        assert noted is bool(n_few) and few_keypoints_noted({"verdict_diagnostics": d.to_dict()}) is noted
    assert not few_keypoints_noted({})  # a record from before the diagnostics
