"""Smoke test of the annotation benchmark at a tiny size (noise-free: everything exact)."""

from __future__ import annotations

import pytest

from forceopt.bench.annotate import run


@pytest.mark.slow  # generates a dataset and starts a loky pool: ~20 s on 2 cores
def test_annotation_benchmark_runs_and_is_exact_without_noise():
    result = run(preset="micro", seed=1, noise_levels=(0.0,), n_items=10)
    acc = result["accuracy"][0]
    assert acc["pnp"]["rotation_error"]["max"] <= 1e-9
    assert acc["contacts_true_poses_error_m"]["n"] == 0 or acc["contacts_true_poses_error_m"]["max"] <= 1e-6
    assert result["batch"]["items_per_second_jobs1"] > 0
