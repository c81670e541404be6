"""Shared by the notebooks: where the committed experiment JSON lives, found from any working directory
(relative to this file, not to the directory Jupyter starts in). The notebooks only read results; they
never train: a missing experiment is an error that names the command which makes it.

Environment: LEARN_PRESET (default ``standard``, the committed sweep in ``results/learn/``; ``tiny``
reads ``results/learn/tiny/``), LEARN_RESULTS (a folder of experiment JSON to read instead, e.g. a
sweep's ``runs/learn/experiments/<preset>/results``), LEARN_RUNS (the sweep's ``--out``, where the runs'
``forces_test.gif`` are; default ``runs/learn/experiments`` under the repository root).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRESET = os.environ.get("LEARN_PRESET", "standard")
COMMITTED = {"standard": ROOT / "results" / "learn", "tiny": ROOT / "results" / "learn" / "tiny"}
RESULTS = Path(os.environ.get("LEARN_RESULTS") or COMMITTED.get(PRESET, ROOT / "runs" / "learn" / "experiments"
                                                                / PRESET / "results"))
RUNS = Path(os.environ.get("LEARN_RUNS") or ROOT / "runs" / "learn" / "experiments")


def load(*names: str) -> dict[str, dict]:
    """{name: RESULTS/<name>.json}; a missing one is refused, naming the command that writes it."""
    missing = [n for n in names if not (RESULTS / f"{n}.json").is_file()]
    if missing:
        raise FileNotFoundError(f"{RESULTS}: no {', '.join(m + '.json' for m in missing)}; the notebooks do not "
                                f"train: run `python -m learn.experiments --preset {PRESET} --only "
                                f"{','.join(missing)}` and point LEARN_RESULTS at its results folder")
    return {n: json.loads((RESULTS / f"{n}.json").read_text()) for n in names}


def rows(doc: dict, kind: str = "model") -> list[dict]:
    return [r for r in doc["rows"] if r["kind"] == kind]


def value(row: dict, metric: str) -> tuple[float, float]:
    """(mean, 95 % half-width; 0 where there is no interval, for error bars) of a row's metric (NaN where
    absent)."""
    m = row["metrics"][metric]
    mean = float("nan") if m["mean"] is None else m["mean"]
    return mean, (0.0 if m["ci95"] is None else m["ci95"])


def has_interval(row: dict, metric: str) -> bool:
    """A 95 % interval needs two seeds or more (one seed has none: its half-width is NaN, written null)."""
    m = row["metrics"][metric]
    return m["n"] >= 2 and m["ci95"] is not None and math.isfinite(m["ci95"])


def interval(row: dict, metric: str, digits: int = 2) -> str:
    """``mean ± half-width``, or ``mean (one seed: no interval)``."""
    mean, h = value(row, metric)
    if not has_interval(row, metric):
        n = row["metrics"][metric]["n"]
        return f"{mean:.{digits}f} (no interval: {n} seed{'' if n == 1 else 's'})"
    return f"{mean:.{digits}f} ± {h:.{digits}f}"


def below(a: dict, b: dict, metric: str, yes: str) -> str:
    """``yes`` when a's 95 % interval lies wholly below b's, ``not separated`` when they overlap, and
    ``no interval`` when either row has fewer than two seeds (one seed shows no difference either way)."""
    if not (has_interval(a, metric) and has_interval(b, metric)):
        return "no interval (one seed): not compared"
    (ma, ha), (mb, hb) = value(a, metric), value(b, metric)
    return yes if ma + ha < mb - hb else "not separated"
