"""An experiment's markdown table."""

from __future__ import annotations

import numpy as np

from learn.experiments.specs import METRICS, Experiment, ExperimentPreset

HEADERS = {"cp_m": "CP (m)", "kp_px": "KP (px)", "rotation": "rot (1-<q,q>²)", "translation_m": "trans (m)",
           "net_force_N": "net F (N)", "net_torque_Nm": "net τ (N·m)", "finger_force_N": "finger F (N)"}


def fmt(m: float, h: float) -> str:
    if not np.isfinite(m):
        return "–"

    def f(x):
        return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"
    if np.isfinite(h) and h <= 1e-9 * max(1.0, abs(m)):  # identical over seeds (a baseline): rounding noise
        return f"{f(m)} ± 0"
    return f(m) if not np.isfinite(h) else f"{f(m)} ± {f(h)}"


def markdown(exp: Experiment, lines: list[dict], preset: ExperimentPreset, command: str,
             checks: list[dict] = ()) -> str:
    cols = [k for k in METRICS if any(np.isfinite(line["metrics"][k][0]) for line in lines)]
    timed = exp.name == "grads"
    head = ["row", "group", "seeds"] + [HEADERS[k] for k in cols] + (["s / run"] if timed else [])
    md = [f"### {exp.title}", "", (f"Preset `{preset.name}` — `{command}`. Mean ± 95 % t-interval over seeds "
                                   "(no interval with one seed); SI units; test split unless the row says otherwise. "
                                   f"Paper: {exp.paper}."), ""]
    if exp.claim:
        md += [f"Claim {exp.claim}.", ""]
    md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for line in lines:
        cells = [line["label"], line["group"], str(line["n"])] + [fmt(*line["metrics"][k][:2]) for k in cols]
        if timed:
            cells.append(fmt(*line["seconds"][:2]) if line.get("seconds") else "")
        md.append("| " + " | ".join(cells) + " |")
    if checks:
        md += ["", "Claim check (a − b paired by training seed, mean ± 95 % t-interval; negative = the claim):", ""]
        md += [f"- {c['comparison']}: {fmt(c['mean'], c['ci95'])} (n={c['n']}) → **{c['verdict']}**" for c in checks]
    return "\n".join(md) + "\n"
