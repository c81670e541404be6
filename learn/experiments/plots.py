"""An experiment's figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from forceopt.data.fileio import atomic_write_bytes
from learn.experiments.specs import Experiment
from learn.experiments.tables import HEADERS


def plot(exp: Experiment, lines: list[dict], path: Path) -> None:
    """KP error (and net-force error where there are forces) per row, with 95 % intervals."""
    import io

    import matplotlib.pyplot as plt  # the backend is the caller's (the CLI picks Agg)

    keys = ["kp_px", "net_force_N"] + (["cp_m"] if exp.name == "tab1" else [])
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6))
    for ax, k in zip(axes, keys):
        if exp.name == "fig8":
            model = [ln for ln in lines if ln["kind"] == "model"]
            xs = [ln["x"] for ln in model]
            m = np.array([ln["metrics"][k][0] for ln in model])
            h = np.nan_to_num(np.array([ln["metrics"][k][1] for ln in model]))
            ax.errorbar(xs, m, yerr=h, fmt="o-", capsize=3)
            ax.set_xlabel("initial rotation noise (°), paired with translation")
        else:
            labels = [f"{ln['label']}" + (f" [{ln['group']}]" if ln["group"] != "all objects" else "") for ln in lines]
            m = np.array([ln["metrics"][k][0] for ln in lines])
            h = np.nan_to_num(np.array([ln["metrics"][k][1] for ln in lines]))
            colors = ["C0" if ln["kind"] == "model" else "0.6" for ln in lines]
            y = np.arange(len(lines))
            ax.barh(y, np.nan_to_num(m), xerr=h, color=colors, capsize=3)
            ax.set_yticks(y)
            ax.set_yticklabels(labels if ax is axes[0] else [""] * len(labels), fontsize=7)
            ax.invert_yaxis()
        ax.set_title(HEADERS[k], fontsize=9)
    fig.suptitle(exp.title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
