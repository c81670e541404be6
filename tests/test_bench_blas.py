"""The BLAS-agreement benchmark (forceopt.bench.blas): settings as environments, and the clip comparison."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from forceopt.bench.blas import _env, compare
from forceopt.fit.uncertainty import CHI2_3_95


def _fit(forces: np.ndarray, cov_n2: float) -> dict:
    T = forces.shape[0]
    return {"forces": forces, "lambda_smooth": 1e5, "sigma_px": 3.0, "n_outliers": 0, "verdict": "ok",
            "ill_conditioned": False, "net_force_rel_error": 0.02, "net_force_cov": np.tile(cov_n2 * np.eye(3), (T, 1, 1))}


def test_a_setting_sets_and_unsets_variables_in_the_child_only(monkeypatch):
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    env = _env("OPENBLAS_CORETYPE+OPENBLAS_NUM_THREADS=1")
    assert "OPENBLAS_CORETYPE" not in env and env["OPENBLAS_NUM_THREADS"] == "1"
    assert _env("")["OPENBLAS_CORETYPE"] == "Haswell"  # the empty setting: the environment as it is
    out = subprocess.run([sys.executable, "-c", "import os; print(os.environ.get('OPENBLAS_CORETYPE'))"],
                         env=_env("OPENBLAS_CORETYPE=Sandybridge"), capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "Sandybridge"


def test_the_comparison_measures_the_net_force_against_its_own_uncertainty():
    g = np.random.default_rng(0)
    a = g.normal(size=(6, 5, 3))
    squeeze = g.normal(size=(6, 1, 3)) * np.array([1, -1, 0, 0, 0])[None, :, None]  # sums to zero per frame
    same_net = compare(_fit(a, 1.0), _fit(a + squeeze, 1.0))
    assert same_net["net_force_rel_diff"] < 1e-12 and same_net["outside_95_share"] == 0.0

    b = a.copy()
    b[:3, 0] += 0.01 * np.sqrt(CHI2_3_95) * np.array([10.0, 0, 0])  # 10× the 95 % radius in 3 of 6 frames
    moved = compare(_fit(a, 1e-4), _fit(b, 1e-4))
    expected = np.linalg.norm(a.sum(1) - b.sum(1)) / np.linalg.norm(a.sum(1))
    assert moved["net_force_rel_diff"] == expected and moved["outside_95_share"] == 0.5

    old = _fit(a, 1.0)
    del old["net_force_cov"]  # a fit saved before the covariance was: the share is unknown, not zero
    assert compare(old, _fit(b, 1.0))["outside_95_share"] is None


def test_the_table_counts_the_clips_that_differ_and_those_called_ill_conditioned():
    from forceopt.bench.blas import render

    def clip(diff, flagged=False, share=0.0):
        return {"B": {"net_force_rel_diff": diff, "ill_conditioned": [flagged, False], "outside_95_share": share}}

    rep = {"settings": ["A", "B"], "datasets": {"noise5": {"clips": {
        "c1": clip(1e-9), "c2": clip(0.004), "c3": clip(0.02, flagged=True, share=0.25)}, "failed": {"c4": ["x"]}}}}
    row = render({"world": rep}).splitlines()[-1]
    assert row == "| world | noise5 | 3 (1 failed) | 2 % (c3) | 2 | 1 | 1 of 2 | 25 % |"
