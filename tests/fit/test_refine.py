"""The refinement stage: the smoothness weight chosen by the marginal likelihood, outliers judged against
the fitted trajectory, the cone penalty last."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from forceopt.fit import FitConfig, fit_sequence
from forceopt.fit.costs.base import Residual
from forceopt.fit.evidence import choose_smoothness
from tests.fit.synthetic import make_sequence, with_far_click


def _linear_gaussian(lam_true: float, seed: int, n_frames: int = 60, n_obs: int = 90):
    """y = J f + ε (σ = 1), f a random walk whose steps have variance 1/λ (units of m|g| = 1); the
    linearisation at x̂ = 0 as the fit's terms would give it."""
    g = np.random.default_rng(seed)
    f = np.cumsum(g.normal(0, lam_true ** -0.5, n_frames))
    J = g.normal(0, 1.0, (n_obs, n_frames))
    y = J @ f + g.normal(0, 1.0, n_obs)
    D = np.eye(n_frames, k=1)[:-1] - np.eye(n_frames)[:-1]
    w_now, w_mag = 5.0, 1e-6
    terms = (Residual("reprojection", -y, J), Residual("smoothness", np.zeros(n_frames - 1), np.sqrt(w_now) * D),
             Residual("magnitude", np.zeros(n_frames), np.sqrt(w_mag) * np.eye(n_frames)))
    return SimpleNamespace(terms=terms), np.eye(n_frames), w_now


@pytest.mark.parametrize("lam_true", [10.0, 1000.0])
@pytest.mark.parametrize("sigma_hint", [1.0, 0.5])
def test_the_evidence_recovers_the_prior_and_the_noise_that_made_the_data(lam_true, sigma_hint):
    """Type-II maximum likelihood on data drawn from the model (σ = 1): the chosen λ is the true one
    within a factor of 4 and σ within 25 % (geometric means over draws; grids 10^0.25 and 2^0.25 apart),
    whatever λ the fit used — also when the σ̂ it is handed runs 2× low, as on sparse clips."""
    lams, sigmas = [], []
    for seed in range(6):
        value, dp, w_now = _linear_gaussian(lam_true, seed)
        c = choose_smoothness(value, dp, w_now, sigma_px=sigma_hint, weight_N=1.0)
        lams.append(c.lambda_smooth)
        sigmas.append(c.sigma_px)
        assert c.w_smooth == pytest.approx(c.lambda_smooth * c.sigma_px ** 2)  # m|g| = 1
    gmean = lambda a: float(np.exp(np.mean(np.log(a))))  # noqa: E731
    assert 0.25 < gmean(np.array(lams) / lam_true) < 4.0, lams
    assert 0.8 < gmean(sigmas) < 1.25, sigmas


def test_a_fixed_sigma_searches_the_lambda_grid():
    """``sigma_range=(1, 1)`` keeps σ̂ (and the grid is exactly the λ grid)."""
    value, dp, w_now = _linear_gaussian(100.0, 0)
    c = choose_smoothness(value, dp, w_now, sigma_px=1.0, weight_N=1.0, sigma_range=(1.0, 1.0))
    assert c.sigma_px == 1.0 and c.w_smooth == pytest.approx(c.lambda_smooth)


def test_no_smoothness_prior_no_choice():
    value, dp, _ = _linear_gaussian(10.0, 0)
    value = SimpleNamespace(terms=tuple(t for t in value.terms if t.name != "smoothness"))
    assert choose_smoothness(value, dp, 1.0, 1.0, 1.0) is None


def test_a_far_click_in_a_four_point_frame_is_set_aside_by_the_trajectory():
    seq, where = with_far_click(make_sequence(2))
    refined = fit_sequence(seq, FitConfig())
    plain = fit_sequence(seq, FitConfig(refine=False, rescue=False))
    assert refined.noise.outliers[where]
    assert refined.noise.n_outliers <= 2  # good points that were set aside come back
    assert refined.ground_truth.net_force_rel_error < 0.02  # the clean clip's own: 1.06 %
    assert refined.cone_violation_N < 0.05 * refined.weight_N
    # the plain fit cannot judge the click (4 points in its frame) and keeps it: measured 1.6 % vs
    # 1.0 % net force (λ_magnitude = 0.03; with 1e-3, whose looser squeeze the click moved more, > 2×)
    assert not plain.noise.outliers[where]
    assert refined.ground_truth.net_force_rel_error < 0.75 * plain.ground_truth.net_force_rel_error
    assert refined.kp_error_px < 0.05


def test_noisy_fit_chooses_its_weight_and_records_it():
    seq = make_sequence(3, noise_px=2.0)
    r = fit_sequence(seq, FitConfig())
    assert r.evidence is not None and r.summary_dict()["lambda_smooth"] == r.evidence.lambda_smooth
    lam, sig = r.evidence.lambda_smooth, r.evidence.sigma_px
    assert r.weights[1] == pytest.approx(lam * sig ** 2 / r.weight_N ** 2)  # at the σ chosen with λ
    assert 0.5 * r.noise.sigma_px < sig < 4.0 * r.noise.sigma_px
    fixed = fit_sequence(seq, FitConfig(lambda_rule="fixed"))
    assert fixed.evidence is None  # the fixed rule keeps lambda_smooth
    assert fixed.weights[1] == pytest.approx(FitConfig().lambda_smooth * max(fixed.noise.sigma_px, 0.5) ** 2
                                             / fixed.weight_N ** 2)
