"""The paper's tables as experiments: ``python -m learn.experiments --preset tiny|standard|converge|paper
[--only NAME[,NAME]] [--seeds N] [--out DIR]``.

An *experiment* is a table (or figure) of rows; a *row* is one :class:`RunSpec` trained with several
seeds and read through one *view* (its test split, its train split, the joint run's separate stage, or
the test split with a perturbed initial state). A run is the resumable unit: it trains with
``learn.train.run(..., resume=True)`` into ``<out>/<preset>/runs/<key>/`` (a killed run continues from its
last checkpoint), and once every view it is asked for has been evaluated, one record
``<out>/<preset>/records/<key>.json`` is written atomically. A run with a record is never redone, and
runs are shared between experiments (the GT-CP model of Tab. 2 is the L_kp row of Tab. 3, the model of
Fig. 8, ...).

Each experiment writes ``<experiment>.json`` (every run's metrics, config digest and command), ``.md``
(mean ± 95 % t-interval over seeds, beside the zero-force / static-hold / pseudo-label-replay baselines
in the same SI units) and ``.png`` into ``<out>/<preset>/results/`` (under ``runs/``, so a sweep leaves
the tree clean), or into ``--results DIR``: the committed tables are regenerated with
``--results results/learn`` (``standard``) and ``--results results/learn/tiny`` (``tiny``).

Presets (:data:`PRESETS`): ``tiny`` (CI: the embedded demo data, 1 seed, a few epochs; shows the
machinery, not the claims), ``standard`` (a generated 4-object synthetic dataset, 3 seeds, the CI
widths, 4 epochs), ``converge`` (the same data trained until val is flat: a cosine schedule, gradient
clipping and early stopping), ``paper`` (the ``paper`` synthetic dataset and the paper's widths; several
sittings).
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
