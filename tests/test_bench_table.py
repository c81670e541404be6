"""The benchmark table's ratio intervals (forceopt.bench.table): pairing, the best fixed λ, the bootstrap."""

from __future__ import annotations

import re

import numpy as np

from forceopt.bench.table import pooled_coverage, ratio_intervals, render


def _records(errors: dict[str, list[float]], dataset: str = "noise5", with_ids: bool = True) -> list[dict]:
    out = []
    for setting, errs in errors.items():
        for i, e in enumerate(errs):
            r = {"dataset": dataset, "setting": setting, "net_force_rel_error": e, "object_class": "novel"}
            if with_ids:
                r["sequence"] = f"clip{i}"
            out.append(r)
    return out


def _ratios(line: str) -> dict[str, tuple[float, float, float]]:
    """{"floor" | "best fixed λ": (point, low, high)} from one line of ratio_intervals."""
    num = r"([0-9.e+-]+)"
    found = re.findall(rf"÷ (floor|best fixed λ) {num} \(90 % interval {num}–{num};", line)
    return {label: tuple(float(x) for x in xs) for label, *xs in found}


def test_ratio_interval_collapses_when_every_clip_has_the_same_ratio():
    rng = np.random.default_rng(0)
    floor = rng.uniform(0.01, 0.1, 9)
    (line,) = ratio_intervals(_records({"default": list(3 * floor), "floor": list(floor)}))
    assert line.startswith("novel, 5 px, default over 9 clips")
    assert _ratios(line) == {"floor": (3, 3, 3)}


def test_best_fixed_is_the_lower_median_and_is_rechosen_per_draw():
    # λ=1 is best on clips 0–5, λ=2 on 6–9. On all clips λ=1 wins (median 0.01): ratio 2. A draw with
    # fewer of clips 0–5 makes λ=2 the better one; re-chosen there the ratio stays 2 (0.8 on a tie),
    # while keeping λ=1 would give 0.02 / 0.04 = 0.5.
    d = [0.02] * 10
    a = [0.01] * 6 + [0.04] * 4
    b = [0.04] * 6 + [0.01] * 4
    (line,) = ratio_intervals(_records({"default": d, "lambda:1": a, "lambda:2": b}))
    point, lo, hi = _ratios(line)["best fixed λ"]
    assert point == 2 and hi == 2
    assert lo == 0.8


def test_pairs_by_clip_not_by_position():
    # the same records shuffled: pairing by id gives the exact ratio 2; by position it would not.
    recs = _records({"default": [0.02, 0.04, 0.08, 0.16], "floor": [0.01, 0.02, 0.04, 0.08]})
    recs = recs[:4] + recs[4:][::-1]
    assert _ratios(ratio_intervals(recs)[0]) == {"floor": (2, 2, 2)}


def test_records_without_ids_pair_by_position_and_noise_free_levels_are_left_out():
    recs = _records({"default": [0.02, 0.04], "floor": [0.01, 0.02]}, with_ids=False)
    recs += _records({"default": [0.5], "floor": [0.001]}, dataset="noise0")
    lines = ratio_intervals(recs)
    assert len(lines) == 1 and "5 px" in lines[0]
    assert _ratios(lines[0]) == {"floor": (2, 2, 2)}


def test_render_has_table_intervals_and_coverage():
    recs = _records({"default": [0.02, 0.03], "floor": [0.01, 0.01]})
    for r in recs:
        r.update(seconds=1.0, verdict="ok", net_force_coverage_95=1.0, max_finger_force_ratio=1.0,
                 contact_force_rel_error=0.5, cone_violation_N=0.0)
    recs[1]["cone_violation_N"] = 0.3
    text = render(recs)
    assert text.startswith("| objects |") and "÷ floor" in text
    (row,) = [line for line in text.splitlines() if "| default |" in line]
    assert "| 0.50 | 1 |" in row  # per-finger median, one clip outside a cone
    assert all(line.count("|") == text.splitlines()[0].count("|") for line in text.splitlines() if line.startswith("|"))
    assert pooled_coverage(recs).startswith("pooled 95 % coverage of the default over 2 noisy clips: 100.0 %")


def test_per_clip_comparison_uses_every_clip_not_the_middle_ones():
    # The default is 15–20× worse on two clips and a little better on the other four, which pushes
    # its median up: the median ratio says worse, the clip-by-clip figures say lower on 4 of 6.
    floor = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.06])
    default = np.array([0.2, 0.3, 0.029, 0.039, 0.049, 0.059])
    (line,) = ratio_intervals(_records({"default": list(default), "floor": list(floor)}))
    geo, better = re.search(r"geometric mean ([0-9.e+-]+), lower on (\d+) of 6", line).groups()
    assert int(better) == 4
    assert float(geo) == float(f"{np.exp(np.mean(np.log(default / floor))):.2g}")
    assert _ratios(line)["floor"][0] > 1
