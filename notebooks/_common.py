"""Shared by the notebooks: where the experiment JSON lives, and running the preset when it is absent.

Environment: LEARN_PRESET (default ``tiny``), LEARN_RESULTS (default ``results/learn``), LEARN_RUNS
(default ``runs/learn/experiments``), LEARN_TRAIN (default 1; 0 = tabulate the finished runs of a
missing experiment instead of training them). Run from the repository root.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

PRESET = os.environ.get("LEARN_PRESET", "tiny")
RESULTS = Path(os.environ.get("LEARN_RESULTS", "results/learn"))
RUNS = Path(os.environ.get("LEARN_RUNS", "runs/learn/experiments"))
TRAIN = os.environ.get("LEARN_TRAIN", "1") != "0"


def load(*names: str) -> dict[str, dict]:
    """{name: results/learn/<name>.json}; runs the missing experiments of PRESET first (resumable)."""
    from learn.experiments import PRESETS, run_preset

    missing = tuple(n for n in names if not (RESULTS / f"{n}.json").is_file())
    if missing:
        run_preset(PRESETS[PRESET], missing, out=RUNS, results=RESULTS, progress=False, train=TRAIN)
    return {n: json.loads((RESULTS / f"{n}.json").read_text()) for n in names}


def rows(doc: dict, kind: str = "model") -> list[dict]:
    return [r for r in doc["rows"] if r["kind"] == kind]


def value(row: dict, metric: str) -> tuple[float, float]:
    """(mean, 95 % half-width; 0 where there is no interval) of a row's metric (NaN where absent)."""
    m = row["metrics"][metric]
    mean = float("nan") if m["mean"] is None else m["mean"]
    return mean, (0.0 if m["ci95"] is None else m["ci95"])
