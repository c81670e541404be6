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
# # Generalisation: the simulator in the loop vs L_force regression (Tab. 3, claim (b))
#
# The paper's Tab. 3 (toy airplane): the L_kp model (simulator in the loop) keeps a small train/test gap
# (55.96 → 105.60 px) while L_force regression on pseudo-labels does not (59.86 → 185.33 px). Here the
# same comparison on the synthetic benchmark, plus what the paper could not run: regression on the **true**
# forces, and force errors against the truth. Numbers are mean ± 95 % t-interval over training seeds,
# read from the committed `results/learn/tab3.json` (`LEARN_PRESET=tiny`: `results/learn/tiny/`;
# `LEARN_RESULTS=DIR`: another sweep's tables). The notebook only reads: `python -m learn.experiments`
# trains.

# %%
# %matplotlib inline
import sys
from pathlib import Path

import learn  # notebooks/ sits beside the learn package: found from any working directory

sys.path.insert(0, str(Path(learn.__file__).resolve().parents[1] / "notebooks"))
import matplotlib.pyplot as plt
import numpy as np
from _common import RUNS, interval, load, rows, value

docs = load("tab3")
tab3 = docs["tab3"]
print("preset:", tab3["preset"], "| seeds:", tab3["seeds"], "| command:", tab3["command"])
print("runs done:", len(tab3["runs"]), "| not run yet:", len(tab3["not_run"]))

# %% [markdown]
# ## Train vs test keypoint error, and force error against the truth

# %%
model = rows(tab3)
for r in model:
    print(f"{r['label']:<48} n={r['n']}  KP {interval(r, 'kp_px')} px   net F {interval(r, 'net_force_N', 3)} N")
for r in rows(tab3, "baseline"):
    print(f"{r['label']:<48} KP {value(r, 'kp_px')[0]:8.2f} px   net F {value(r, 'net_force_N')[0]:7.3f} N")

# %%
methods = sorted({r["label"].rsplit(", ", 1)[0] for r in model}, key=[r["label"].rsplit(", ", 1)[0] for r in model].index)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
for ax, metric, unit in ((axes[0], "kp_px", "KP error (px)"), (axes[1], "net_force_N", "net-force error vs truth (N)")):
    for j, split in enumerate(("train", "test")):
        vals = [next((value(r, metric) for r in model if r["label"] == f"{m}, {split}"), (np.nan, 0)) for m in methods]
        x = np.arange(len(methods)) + 0.38 * j
        ax.bar(x, [v[0] for v in vals], 0.38, yerr=[v[1] for v in vals], capsize=3, label=split)
    ax.set_xticks(np.arange(len(methods)) + 0.19)
    ax.set_xticklabels([m.replace(" (simulator in the loop)", "\n(sim in the loop)").replace(" on ", "\non ") for m in methods], fontsize=7)
    ax.set_ylabel(unit)
    ax.legend()
fig.tight_layout()

# %% [markdown]
# The generalisation gap (test − train KP px) per method, per seed: the claim is that the
# simulator-in-the-loop gap is the smaller one.

# %%
for m in methods:
    tr = next((r for r in model if r["label"] == f"{m}, train"), None)
    te = next((r for r in model if r["label"] == f"{m}, test"), None)
    if tr and te:
        print(f"{m:<42} train {value(tr, 'kp_px')[0]:8.2f}  test {value(te, 'kp_px')[0]:8.2f}  "
              f"ratio {value(te, 'kp_px')[0] / value(tr, 'kp_px')[0]:.2f}")

# %% [markdown]
# ## Per object (test split, every seed's run)

# %%
per = {}
for key, run in tab3["runs"].items():
    label = run["spec"]["mode"] + ("" if not run["spec"]["labels"] else f" ({run['spec']['labels']} labels)")
    for obj, m in run["views"]["test"]["per_object"].items():
        per.setdefault((label, obj), []).append(m["kp_px"])
for (label, obj), v in sorted(per.items()):
    print(f"{label:<28} {obj:<32} KP {np.mean(v):8.2f} px over {len(v)} seed(s)")

# %% [markdown]
# ## A few test clips: predicted (left) vs true (right) forces
#
# Each run writes `forces_test.gif` (forceopt.viz force arrows). The first seed's GT-CP (simulator in the
# loop) and L_force models side by side:

# %%
from IPython.display import Image, display

for key in sorted(tab3["runs"]):
    if key.endswith("-s0"):
        gif = RUNS / tab3["preset"] / "runs" / key / "forces_test.gif"
        if gif.is_file():
            print(key)
            display(Image(filename=str(gif)))
