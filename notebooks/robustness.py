# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Robustness to initial-pose noise (Fig. 8, claim (d))
#
# The GT-CP model evaluated with its initial state rotated by exactly θ about a uniform random axis and
# moved by exactly d in a uniform random direction — both the network's input and the simulator's s0 —
# on paired levels (θ°, d m). Each level: the mean over the noise draws of one training seed, then mean ±
# 95 % t-interval over training seeds. Reads `results/learn/fig8.json`.

# %%
# %matplotlib inline
import sys
from pathlib import Path

import learn  # notebooks/ sits beside the learn package: found from any working directory

sys.path.insert(0, str(Path(learn.__file__).resolve().parents[1] / "notebooks"))
import matplotlib.pyplot as plt
import numpy as np
from _common import below, interval, load, rows, value

fig8 = load("fig8")["fig8"]
print("preset:", fig8["preset"], "| seeds:", fig8["seeds"], "| command:", fig8["command"])

# %%
model = rows(fig8)
for r in model:
    print(f"{r['label']:<16} n={r['n']}  KP {interval(r, 'kp_px')} px  "
          f"rot {value(r, 'rotation')[0]:.4f}  trans {value(r, 'translation_m')[0]:.4f} m")

# %%
fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
xs = [r["x"] for r in model]
for ax, metric, unit in zip(axes, ("kp_px", "rotation", "translation_m"), ("KP error (px)", "1 − ⟨q̂,q⟩²", "translation (m)")):
    ax.errorbar(xs, [value(r, metric)[0] for r in model], yerr=[value(r, metric)[1] for r in model], fmt="o-", capsize=3)
    ax.set_xlabel("rotation noise (°), paired translation")
    ax.set_ylabel(unit)
    # every noise draw of every seed, to show the spread behind the means
    for run in fig8["runs"].values():
        pts = [(v["degrees"], d[metric]) for name, v in run["views"].items() if name.startswith("noise:")
               for d in v["draws"] if metric in d]
        if pts:
            ax.scatter(*zip(*pts), s=6, color="0.6", alpha=0.6)
fig.tight_layout()

# %% [markdown]
# Claim (d): the error grows with the noise — the KP error at the largest level against the noise-free one.

# %%
if len(model) >= 2:
    lo, hi = model[0], model[-1]
    print(f"{lo['label']}: {interval(lo, 'kp_px')} px → {hi['label']}: {interval(hi, 'kp_px')} px "
          f"({below(lo, hi, 'kp_px', 'grows, intervals separated')})")
    print("monotone in the means:", bool(np.all(np.diff([value(r, "kp_px")[0] for r in model]) > 0)))
