"""Statistics over seeds: mean ± 95 % t-interval per row, and the claims' paired comparisons."""

from __future__ import annotations

import numpy as np

from learn.experiments.specs import METRICS, Experiment, Row, view_name

SHOWN_BASELINES = ("zero_force", "static_hold", "pseudo_label")


def mean_ci(values) -> tuple[float, float, int]:
    """(mean, half-width of the 95 % t-interval, n) of the finite values; half-width NaN for n < 2."""
    from scipy import stats

    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    n = len(v)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(v[0]), float("nan"), 1
    return float(v.mean()), float(stats.t.ppf(0.975, n - 1) * v.std(ddof=1) / np.sqrt(n)), n


def summarize_rows(exp: Experiment, records: dict[str, dict], seeds: int) -> list[dict]:
    """One dict per table line (the rows, then each group's baselines): label, group, n seeds, per
    metric (mean, ci) over seeds, x, and seconds (mean) for the gradient comparison."""
    out = []
    for row in exp.rows:
        recs = [records.get(row.spec.with_seed(s).key) for s in range(seeds)]
        recs = [r for r in recs if r is not None]
        vals = [r["views"].get(view_name(row), {}).get("model", {}) for r in recs]
        out.append({"label": row.label, "group": row.group, "kind": "model", "x": row.x, "n": len(vals),
                    "metrics": {k: mean_ci([v.get(k) for v in vals]) for k in METRICS},
                    "seconds": mean_ci([r["seconds"] for r in recs])})

    def baseline_row(label: str, group: str, vals: list[dict]) -> dict:
        return {"label": label, "group": group, "kind": "baseline", "x": None, "n": len(vals),
                "metrics": {k: mean_ci([v.get(k) for v in vals]) for k in METRICS}}

    def first_per_seed(rows: list[Row], pick) -> list[dict]:
        """One baseline value per seed (baselines do not depend on it): from the first run that has it."""
        vals = []
        for s in range(seeds):
            for r in rows:
                rec = records.get(r.spec.with_seed(s).key)
                v = pick(rec["views"]) if rec else None
                if v is not None:
                    vals.append(v)
                    break
        return vals

    for group in dict.fromkeys(r.group for r in exp.rows):
        rows = [r for r in exp.rows if r.group == group]
        for b in SHOWN_BASELINES:
            vals = first_per_seed(rows, lambda views, b=b: views["test"]["baselines"].get(b))
            if vals:
                out.append(baseline_row(f"baseline: {b.replace('_', ' ')}", group, vals))
            else:  # pseudo-label replay: labels exist for the train clips only, so its row is the train view's
                vals = first_per_seed(rows, lambda views, b=b: views.get("train", {}).get("baselines", {}).get(b))
                if vals:
                    out.append(baseline_row(f"baseline: {b.replace('_', ' ')}, train", group, vals))
    return out


def paired(records: dict, a: Row, b: Row, metric: str, seeds: int) -> tuple[float, float, int]:
    """mean ± 95 % t-interval over seeds of (a − b) for ``metric``, paired by training seed."""
    d = []
    for s in range(seeds):
        ra, rb = records.get(a.spec.with_seed(s).key), records.get(b.spec.with_seed(s).key)
        if ra is None or rb is None:
            continue
        va = ra["views"].get(view_name(a), {}).get("model", {}).get(metric)
        vb = rb["views"].get(view_name(b), {}).get("model", {}).get(metric)
        if va is not None and vb is not None:
            d.append(va - vb)
    return mean_ci(d)


def verdicts(exp: Experiment, records: dict, seeds: int) -> list[dict]:
    """The claim's comparisons (a − b < 0 is the claim), paired by seed: ``held`` when the 95 % interval of
    the difference lies below 0, ``refuted`` above 0, otherwise ``not shown`` (or ``not run``)."""
    rows = {(r.label, r.group): r for r in exp.rows}
    pairs = []
    if exp.name == "tab1":
        for g in dict.fromkeys(r.group for r in exp.rows):
            for m in ("cp_m", "kp_px"):
                pairs.append((f"joint − separate, {m}, {g}", rows[("L_kp + L_cp (joint)", g)],
                              rows[("L_kp / L_cp (separate)", g)], m))
    elif exp.name == "tab3":
        lkp, lf = "L_kp (simulator in the loop)", "L_force on forceopt-fit pseudo-labels"
        pairs.append(("L_kp − L_force(fit), test kp_px", rows[(f"{lkp}, test", "all objects")],
                      rows[(f"{lf}, test", "all objects")], "kp_px"))
        pairs.append(("L_kp − L_force(true forces), test kp_px", rows[(f"{lkp}, test", "all objects")],
                      rows[("L_force on the true forces, test", "all objects")], "kp_px"))
    elif exp.name == "fig7":
        scratch = next(r for r in exp.rows if "no pre-training" in r.label)
        for r in exp.rows:
            if r.label.endswith("pre-trained"):
                pairs.append((f"{r.label} − {scratch.label}, kp_px", r, scratch, "kp_px"))
    elif exp.name == "fig8":
        lo, hi = exp.rows[0], exp.rows[-1]
        for m in ("kp_px", "rotation", "translation_m"):
            pairs.append((f"({lo.label}) − ({hi.label}), {m}", lo, hi, m))
    out = []
    for what, a, b, m in pairs:
        mean, h, n = paired(records, a, b, m, seeds)
        verdict = ("not run" if n == 0 else "one seed: no interval" if n == 1 else
                   "held" if mean + h < 0 else "refuted" if mean - h > 0 else "not shown")
        out.append({"comparison": what, "mean": mean, "ci95": h, "n": n, "verdict": verdict})
    return out
