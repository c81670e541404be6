"""Issue 23: a fit on noise-free annotations is near-exact whatever the recording, including forces that
change fast (the demo preset's: 10–45 % of m|g| a frame), where the σ-floored prior weights used to bias
them — worst at the clip's last frames, which only one frame's keypoints pin (results/fit_short_clips.md)."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.fit import FitConfig, fit_sequence
from forceopt.fit.scales import NoiseEstimate
from forceopt.fit.stages.refine import clean_continuation_runs
from tests.fit.synthetic import make_sequence

# The fit's model reproduces this clip's keypoints exactly (its own simulator made them), so only the
# solves' stopping rule limits the fit: measured 3.6e-7 with the continuation (residual 3e-8 px), 2.3 %
# without it (``clean_steps=0``, the bias it removes). 1e-4 leaves the stopping rule a 270× margin and
# is 50× inside issue 23's bar for clean data (0.5 %).
CLEAN_NET_FORCE_TOL = 1e-4


def test_a_clean_clip_whose_forces_change_fast_fits_near_exact():
    seq = make_sequence(0, wobble=1.0)  # the net force changes by up to 8 % of m|g| a frame
    change = np.abs(np.diff(seq.gt_forces.sum(1), axis=0)).max() / (seq.object.mass * 9.81)
    assert change > 0.05
    r = fit_sequence(seq, FitConfig())
    assert r.noise.at_floor
    assert r.ground_truth.net_force_rel_error < CLEAN_NET_FORCE_TOL
    assert r.verdict.label == "ok"


@pytest.mark.parametrize("sigma, at_floor, residual, runs", [
    (1e-3, True, 0.05, True),     # σ̂ at its floor: the per-frame poses fit exactly
    (0.25, False, 0.05, True),    # σ̂ from tracks on a clean clip: the fit explains far more than σ̂ allows
    (0.3, False, 0.25, False),    # real noise of 0.3 px: the residual is near σ̂, the floored weights stay
    (3.0, False, 0.5, False),     # noisy annotations never: the evidence chooses there
])
def test_the_clean_continuation_runs_only_where_the_annotations_beat_their_noise(sigma, at_floor, residual, runs):
    noise = NoiseEstimate(sigma, at_floor, 100)
    assert clean_continuation_runs(FitConfig(), noise, residual) is runs
    for explicit in (FitConfig(clean_steps=0), FitConfig(lambda_rule="fixed"), FitConfig(w_smooth=1e-6),
                     FitConfig(prior="minnorm", w_magnitude=1e-8)):
        assert clean_continuation_runs(explicit, noise, residual) is False  # weights as the user gave them
