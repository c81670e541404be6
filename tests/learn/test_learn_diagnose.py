"""The diagnosis runs end to end on two demo clips: overfit steps, then the rollout's gradients."""

from __future__ import annotations

from learn.diagnose import diagnose


def test_the_diagnosis_overfits_and_compares_the_gradients():
    d = diagnose("gt-cp", clips=2, steps=3)
    # the default head starts at the static hold, on the same clips, to the metric's rounding
    assert abs(d.start_kp_px - d.static_hold_kp_px) <= 1e-9 * d.static_hold_kp_px
    assert len(d.grad_per_step["head_output_exact"]) == len(d.grad_per_step["head_output_central"]) == 9
    assert d.exact_vs_central_rel < 1e-4  # measured 1e-7 – 1e-6 (results/learn/diagnosis.md)
