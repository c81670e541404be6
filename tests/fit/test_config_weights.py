"""The prior weights: data-driven by default; the former fixed px²/N² table only by explicit request."""

from __future__ import annotations

import pytest

from forceopt.errors import ForceoptError
from forceopt.fit.config import LEGACY_WEIGHTS, FitConfig, Prior, legacy_weights
from forceopt.fit.scales import NoiseEstimate, ProblemScales


def test_weights_need_the_sequence_scales():
    """No silent fallback to the fixed table: without scales the weights are an error naming the table."""
    with pytest.raises(ForceoptError, match="legacy_weights"):
        FitConfig().weights(None)


def test_weights_scale_lambda_with_the_noise_and_the_weight():
    scales = ProblemScales(NoiseEstimate(2.0, False, 10), 5.0)
    wm, ws = FitConfig().weights(scales)
    assert wm == pytest.approx(FitConfig().lambda_magnitude * 2.0 ** 2 / 5.0 ** 2)
    assert ws == pytest.approx(FitConfig().lambda_smooth * 2.0 ** 2 / 5.0 ** 2)
    assert FitConfig(w_magnitude=1e-8, w_smooth=1e-6).weights(scales) == (1e-8, 1e-6)


def test_the_legacy_table_is_asked_for_by_name():
    assert legacy_weights("minnorm") == (1e-8, 0.0)
    assert legacy_weights("smooth") == (1e-7, 1e-6)
    assert legacy_weights("minnorm+smooth") == (1e-8, 1e-6)
    assert set(LEGACY_WEIGHTS) == set(Prior)
    with pytest.raises(ForceoptError, match="choose one of"):
        legacy_weights("nope")
