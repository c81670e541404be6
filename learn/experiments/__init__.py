"""The paper's tables as experiments: ``python -m learn.experiments`` trains (resumably) and tabulates
them.

An experiment is a table of rows; a row is one :class:`RunSpec` over seeds, read through one view. Each
run is recorded once and shared between experiments, so a sweep cut off in any sitting resumes without
redoing a run. Modules, one concept each: specs (what a run, row, experiment and preset are), presets
(:data:`PRESETS`), catalog (:func:`experiments`), runner (train, evaluate, record one run), stats
(intervals and claim checks), tables (markdown), plots, sweep (:func:`run_preset`), cli. The record
layout, the outputs and the presets' history: docs/notes.md, "Experiments (issue 21)".
"""

from learn.experiments.catalog import EXPERIMENTS, experiments
from learn.experiments.cli import main
from learn.experiments.plots import plot
from learn.experiments.presets import PRESETS
from learn.experiments.runner import Runner, digest, read_record
from learn.experiments.specs import (
    CAN,
    DRILL,
    HAMMER,
    KEY_MAX,
    METRICS,
    PITCHER,
    PLANE,
    SKILLET,
    STANDIN,
    Experiment,
    ExperimentPreset,
    Row,
    RunSpec,
    view_name,
)
from learn.experiments.stats import SHOWN_BASELINES, mean_ci, paired, summarize_rows, verdicts
from learn.experiments.sweep import run_preset, views_needed, write_results
from learn.experiments.tables import HEADERS, fmt, markdown

__all__ = ["CAN", "DRILL", "EXPERIMENTS", "HAMMER", "HEADERS", "KEY_MAX", "METRICS", "PITCHER", "PLANE", "PRESETS",
           "SHOWN_BASELINES", "SKILLET", "STANDIN", "Experiment", "ExperimentPreset", "Row", "RunSpec", "Runner",
           "digest", "experiments", "fmt", "main", "markdown", "mean_ci", "paired", "plot", "read_record",
           "run_preset", "summarize_rows", "verdicts", "view_name", "views_needed", "write_results"]
