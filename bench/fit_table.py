"""The fit benchmark's table for results/README.md, from the per-clip records (``--jsonl``) of its runs.

    python bench/fit_table.py results/fit_benchmark_paper_trust_clips.jsonl results/fit_benchmark_novel_trust_clips.jsonl

One row per object class × noise level × setting: median (p90) net-force error, its ratio to the floor
row of the same class and level, to the best fixed-λ row (``lambda:L``), max finger force ÷ the true
maximum, verdicts, few-keypoint clips flagged, the 95 % coverage and seconds per fit. Below the table,
the coverage pooled over every noisy clip of the default setting in all the files given, with a
bootstrap interval over clips (a clip's frames are strongly correlated, so clips are the draws).
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np


def _pct(x: float) -> str:
    return f"{100 * x:.2g} %" if x >= 0.001 else f"{100 * x:.1g} %"


def rows(clips: list[dict]) -> list[str]:
    """Markdown rows from per-clip records (the ``--jsonl`` file's lines)."""
    g = defaultdict(list)
    for r in clips:
        g[(r.get("object_class", "standin"), r["dataset"], r["setting"])].append(r)
    med = {k: float(np.median([r["net_force_rel_error"] for r in v])) for k, v in g.items()}
    out = []
    for (cls, ds, setting), v in sorted(g.items(), key=lambda kv: (kv[0][0], float(kv[0][1][5:]), kv[0][2])):
        f = np.array([r["net_force_rel_error"] for r in v])
        floor = med.get((cls, ds, "floor"))
        fixed = [m for (c, d, s), m in med.items() if c == cls and d == ds and s.startswith("lambda:")]
        best_fixed = min(fixed) if fixed else None
        if setting == "floor":
            out.append(f"| {cls} | {ds[5:]} px | floor | {len(v)} | {_pct(np.median(f))} ({_pct(np.percentile(f, 90))})"
                       " | 1 | – | – | – | – | – | – |")
            continue
        ratio = lambda ref: "–" if not ref else f"{np.median(f) / ref:.2g}"  # noqa: E731
        mr = [r.get("max_finger_force_ratio") or 0.0 for r in v]
        verdicts = [r.get("verdict", "") for r in v]
        few = [r for r in v if r.get("few_visible")]
        cov = [r["net_force_coverage_95"] for r in v if r.get("net_force_coverage_95") is not None]
        out.append(f"| {cls} | {ds[5:]} px | {setting} | {len(v)} | {_pct(np.median(f))} ({_pct(np.percentile(f, 90))})"
                   f" | {ratio(floor)} | {ratio(best_fixed)} | {max(mr):.2f} | "
                   f"{verdicts.count('ok')}/{verdicts.count('suspect')}/{verdicts.count('failed')} | "
                   f"{sum(r.get('verdict') == 'suspect' for r in few)}/{len(few)} | "
                   f"{100 * np.mean(cov):.0f} % | {np.median([r['seconds'] for r in v]):.1f} |")
    return out


def pooled_coverage(clips: list[dict], n_boot: int = 2000, seed: int = 0) -> str:
    """One line: the default setting's 95 % coverage pooled over its noisy clips, with a 90 % bootstrap
    interval resampling clips (each record's coverage is the fraction of its frames inside)."""
    cov = np.array([r["net_force_coverage_95"] for r in clips if r.get("setting") == "default"
                    and float(r["dataset"][5:]) > 0 and r.get("net_force_coverage_95") is not None])
    if not len(cov):
        return "pooled 95 % coverage: no noisy default fit with an uncertainty"
    boot = np.random.default_rng(seed).choice(cov, (n_boot, len(cov))).mean(1)
    lo, hi = np.percentile(boot, [5, 95])
    return (f"pooled 95 % coverage of the default over {len(cov)} noisy clips: {100 * cov.mean():.1f} % "
            f"(90 % bootstrap interval over clips {100 * lo:.1f}–{100 * hi:.1f} %; "
            f"{int((cov < 1).sum())} clip(s) with a frame outside)")


HEADER = ("| objects | noise | setting | n | net force median (p90) | ÷ floor | ÷ best fixed λ | max finger force "
          "÷ true max | verdicts ok/suspect/failed | few-keypoint clips flagged | 95 % coverage | s / fit |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def main(argv: list[str]) -> int:
    clips = [json.loads(line) for path in argv for line in open(path) if line.strip()]
    print(HEADER)
    print("\n".join(rows(clips)))
    print()
    print(pooled_coverage(clips))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
