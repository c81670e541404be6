"""The fit benchmark script at a tiny size (the full run is ``python bench/fit_benchmark.py``)."""

from __future__ import annotations

from itertools import pairwise

import pytest

from forceopt.bench.fit import FLOOR_LAMBDAS, run, subset
from forceopt.fit.evidence import LAMBDA_GRID


def test_subset_is_documented_and_seeded():
    ids = [f"s{i:02d}" for i in range(50)]
    a, b = subset(ids, 30, seed=0), subset(list(reversed(ids)), 30, seed=0)
    assert a == b and len(set(a)) == 30 and a == sorted(a)
    assert subset(ids[:5], 30, seed=0) == ids[:5]


def test_the_floor_searches_every_weight_the_fit_can_choose():
    """The floor's oracle picks each clip's best smoothness weight; searching less than the evidence's range
    (it stopped at 1e5 while the evidence picks ~1e7 on many clips) made it no floor."""
    assert min(FLOOR_LAMBDAS) <= min(LAMBDA_GRID) and max(FLOOR_LAMBDAS) >= max(LAMBDA_GRID)
    assert all(b / a <= 10 ** 0.5 * (1 + 1e-9) for a, b in pairwise(FLOOR_LAMBDAS))


@pytest.mark.slow
def test_benchmark_smoke_micro(tmp_path):
    """The runner end to end on one micro clip: the noise-free specialist (the legacy minimum-norm prior,
    its px² weights near zero) fits the clean clip exactly, and the data-driven default denoises the
    noisy one (ends closer to the clean keypoints than the annotations are). On the noisy clip the legacy
    prior's forces are far off (net force 2000 %, the default's 36 %: this clip's depth is weakly
    observed), which is why it is not the default. (Since the cone stage's solve from inside the cones,
    its keypoints denoise too — 2.7 px from the clean ones, formerly 5.7 px — so the forces tell them
    apart, not the keypoints.)"""
    report = run(preset="micro", seed=0, n_clips=1, priors=("minnorm", "default"), out=tmp_path)
    clean = report["datasets"]["clean"]["priors"]["minnorm"]
    noisy = report["datasets"]["noisy"]["priors"]["default"]
    assert clean["n"] == 1 and clean["kp_error_px"]["median"] <= 0.5
    assert clean["net_force_rel_error"]["median"] <= 0.02
    assert noisy["denoises"] and noisy["within_1.2x_of_annotations"]
    legacy = report["datasets"]["noisy"]["priors"]["minnorm"]
    assert legacy["net_force_rel_error"]["median"] > 10 * noisy["net_force_rel_error"]["median"]
