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
# # Few-shot on held-out objects (Fig. 7, claim (c))
#
# The paper pre-trains on the toy airplane and fine-tunes on 1, 5 or 10 examples of the held-out objects
# (lr 1e-4), and reports that 1-shot with pre-training about matches 10-shot without. Here a shot is one
# *recording* (all of its clips), the model is the GT-CP one, and every bar is mean ± 95 % t-interval over
# seeds of both the pre-training and the shot selection. Reads `results/learn/fig7.json`.

# %%
# %matplotlib inline
import sys
from pathlib import Path

import learn  # notebooks/ sits beside the learn package: found from any working directory

sys.path.insert(0, str(Path(learn.__file__).resolve().parents[1] / "notebooks"))
import matplotlib.pyplot as plt
from _common import below, interval, load, rows, value

fig7 = load("fig7")["fig7"]
print("preset:", fig7["preset"], "| seeds:", fig7["seeds"], "| command:", fig7["command"])
print("not run yet:", fig7["not_run"])

# %%
model = rows(fig7)
for r in model:
    print(f"{r['label']:<32} n={r['n']}  KP {interval(r, 'kp_px')} px  net F {value(r, 'net_force_N')[0]:7.3f} N")

# %%
fig, ax = plt.subplots(figsize=(6, 3.6))
pre = [r for r in model if r["label"].endswith("pre-trained")]
ax.errorbar([r["x"] for r in pre], [value(r, "kp_px")[0] for r in pre], yerr=[value(r, "kp_px")[1] for r in pre],
            fmt="o-", capsize=3, label="with pre-training")
for r in model:
    if "no pre-training" in r["label"]:
        ax.errorbar([r["x"]], [value(r, "kp_px")[0]], yerr=[value(r, "kp_px")[1]], fmt="s", capsize=3,
                    label=r["label"])
    if r["label"] == "whole training set":
        ax.axhline(value(r, "kp_px")[0], color="0.5", ls="--", label="whole training set")
for b in rows(fig7, "baseline"):
    ax.axhline(value(b, "kp_px")[0], color="0.8", ls=":", label=b["label"])
ax.set_xlabel("recordings per held-out object")
ax.set_ylabel("test KP error (px)")
ax.legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# Claim (c): pre-training helps few-shot — compare the largest-shot run without pre-training with the
# pre-trained runs (intervals overlapping = not shown at this many seeds; one seed has no interval).

# %%
scratch = next((r for r in model if "no pre-training" in r["label"]), None)
if scratch is not None:
    for r in pre:
        print(f"{r['label']:<24} {interval(r, 'kp_px')}  vs {scratch['label']} {interval(scratch, 'kp_px')}: "
              f"{below(r, scratch, 'kp_px', 'better')}")
