"""The fit benchmark's markdown table, from the per-clip records (``--jsonl``) of its runs.

One row per object class × noise level × setting: median (p90) net-force error, its ratio to the floor
row of the same class and level, to the best fixed-λ row (``lambda:L``), max finger force ÷ the true
maximum, the median per-finger force error, how many clips end with a finger more than CONE_TOL_N
outside its friction cone, verdicts, few-keypoint clips noted, the 95 % coverage and seconds per fit. Below the table:
how sure those two ratios are (a bootstrap over clips, :func:`ratio_intervals`), and the coverage pooled
over every noisy clip of the default setting (:func:`pooled_coverage`).

A clip is the unit of every interval here: its frames share one motion, one grasp and one noise draw,
so they are far from independent.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from forceopt.bench.fit import few_keypoints_noted

HEADER = ("| objects | noise | setting | n | net force median (p90) | ÷ floor | ÷ best fixed λ | max finger force "
          "÷ true max | per-finger error median | clips outside a cone | verdicts ok/suspect/failed | "
          "few-keypoint clips noted | 95 % coverage | s / fit |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
CONE_TOL_N = 0.05  # N: a violation counted in "clips outside a cone" (a penalty leaves ~1e-2 N)


def _pct(x: float) -> str:
    return f"{100 * x:.2g} %" if x >= 0.001 else f"{100 * x:.1g} %"


def _groups(clips: list[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """(object class, dataset, setting) → that group's records."""
    g = defaultdict(list)
    for r in clips:
        g[(r.get("object_class", "standin"), r["dataset"], r["setting"])].append(r)
    return g


def _level(dataset: str) -> float:
    return float(dataset[5:])  # "noise5" → 5.0


def _ratio(errors: np.ndarray, ref: float | None) -> str:
    return "–" if not ref else f"{np.median(errors) / ref:.2g}"


def rows(clips: list[dict]) -> list[str]:
    """Markdown rows from per-clip records (the ``--jsonl`` file's lines)."""
    g = _groups(clips)
    med = {k: float(np.median([r["net_force_rel_error"] for r in v])) for k, v in g.items()}
    out = []
    for (cls, ds, setting), v in sorted(g.items(), key=lambda kv: (kv[0][0], _level(kv[0][1]), kv[0][2])):
        f = np.array([r["net_force_rel_error"] for r in v])
        floor = med.get((cls, ds, "floor"))
        fixed = [m for (c, d, s), m in med.items() if c == cls and d == ds and s.startswith("lambda:")]
        best_fixed = min(fixed) if fixed else None
        if setting == "floor":
            out.append(f"| {cls} | {ds[5:]} px | floor | {len(v)} | {_pct(np.median(f))} ({_pct(np.percentile(f, 90))})"
                       " | 1 | – | – | – | – | – | – | – | – |")
            continue
        mr = [r.get("max_finger_force_ratio") or 0.0 for r in v]
        verdicts = [r.get("verdict", "") for r in v]
        few = [r for r in v if r.get("few_visible")]
        cov = [r["net_force_coverage_95"] for r in v if r.get("net_force_coverage_95") is not None]
        finger = [r["contact_force_rel_error"] for r in v if r.get("contact_force_rel_error") is not None]
        outside = sum((r.get("cone_violation_N") or 0.0) > CONE_TOL_N for r in v)
        out.append(f"| {cls} | {ds[5:]} px | {setting} | {len(v)} | {_pct(np.median(f))} ({_pct(np.percentile(f, 90))})"
                   f" | {_ratio(f, floor)} | {_ratio(f, best_fixed)} | {max(mr):.2f} | "
                   f"{np.median(finger) if finger else float('nan'):.2f} | {outside} | "
                   f"{verdicts.count('ok')}/{verdicts.count('suspect')}/{verdicts.count('failed')} | "
                   f"{sum(few_keypoints_noted(r) for r in few)}/{len(few)} | "
                   f"{100 * np.mean(cov):.0f} % | {np.median([r['seconds'] for r in v]):.1f} |")
    return out


def ratio_intervals(clips: list[dict], setting: str = "default", n_boot: int = 2000,
                    seed: int = 0) -> list[str]:
    """One line per object class × noisy level: ``setting``'s median net-force error ÷ the floor's, and
    ÷ the best fixed λ's, each with a 90 % bootstrap interval, and the same comparison clip by clip
    (geometric mean of the per-clip ratios; on how many clips ``setting`` has the lower error).

    The bootstrap resamples *clips* with replacement, paired: a drawn clip brings its record of every
    setting, and the best fixed λ is chosen again in each draw (choosing it once, on all clips, would
    make the reference look better than any setting chosen in advance). Only clips that every setting of
    the group ran enter. With 8 clips the median is the mean of the 4th and 5th, so one clip can move
    a ratio by a factor of two; the interval says how far, and the per-clip figures do not depend on
    which clips sit in the middle.
    """
    g = _groups(clips)
    out = []
    for cls, ds in sorted({(c, d) for c, d, _ in g if _level(d) > 0}, key=lambda k: (k[0], _level(k[1]))):
        group = {s: v for (c, d, s), v in g.items() if c == cls and d == ds}
        # Floor records written before they carried their clip's id pair by position: the benchmark
        # runs every setting over the same ids in the same order.
        by_id = all("sequence" in r for v in group.values() for r in v)
        by_setting = {s: {(r["sequence"] if by_id else i): r["net_force_rel_error"] for i, r in enumerate(v)}
                      for s, v in group.items()}
        if setting not in by_setting:
            continue
        refs = {"floor": ["floor"] if "floor" in by_setting else [],
                "best fixed λ": sorted(s for s in by_setting if s.startswith("lambda:"))}
        rng = np.random.default_rng(seed)
        parts = []
        for label, names in refs.items():
            if not names:
                continue
            seqs = sorted(set(by_setting[setting]).intersection(*(by_setting[s] for s in names)))
            x = np.array([by_setting[setting][q] for q in seqs])  # (n,)
            y = np.array([[by_setting[s][q] for q in seqs] for s in names])  # (n_refs, n)
            idx = rng.integers(0, len(seqs), (n_boot, len(seqs)))  # (n_boot, n) clip draws
            med_y = np.median(y, axis=1)  # (n_refs,)
            point = np.median(x) / med_y.min()
            boot = np.median(x[idx], axis=1) / np.median(y[:, idx], axis=2).min(axis=0)
            lo, hi = np.percentile(boot, [5, 95])
            # clip by clip against the reference the point estimate chose (ties to 0 error: no ratio)
            ref = y[int(np.argmin(med_y))]
            ok = (x > 0) & (ref > 0)
            geo = float(np.exp(np.mean(np.log(x[ok] / ref[ok])))) if ok.any() else float("nan")
            parts.append(f"÷ {label} {point:.2g} (90 % interval {lo:.2g}–{hi:.2g}; per clip: geometric mean "
                         f"{geo:.2g}, lower on {int((x < ref).sum())} of {len(x)})")
        if parts:
            out.append(f"{cls}, {ds[5:]} px, {setting} over {len(by_setting[setting])} clips: " + "; ".join(parts))
    return out


def pooled_coverage(clips: list[dict], n_boot: int = 2000, seed: int = 0) -> str:
    """One line: the default setting's 95 % coverage pooled over its noisy clips, with a 90 % bootstrap
    interval resampling clips (each record's coverage is the fraction of its frames inside)."""
    cov = np.array([r["net_force_coverage_95"] for r in clips if r.get("setting") == "default"
                    and _level(r["dataset"]) > 0 and r.get("net_force_coverage_95") is not None])
    if not len(cov):
        return "pooled 95 % coverage: no noisy default fit with an uncertainty"
    boot = np.random.default_rng(seed).choice(cov, (n_boot, len(cov))).mean(1)
    lo, hi = np.percentile(boot, [5, 95])
    return (f"pooled 95 % coverage of the default over {len(cov)} noisy clips: {100 * cov.mean():.1f} % "
            f"(90 % bootstrap interval over clips {100 * lo:.1f}–{100 * hi:.1f} %; "
            f"{int((cov < 1).sum())} clip(s) with a frame outside)")


def render(clips: list[dict]) -> str:
    """The table, the ratio intervals and the pooled coverage, as printed by ``bench/fit_table.py``."""
    return "\n".join([HEADER, *rows(clips), "", *ratio_intervals(clips), "", pooled_coverage(clips)])
