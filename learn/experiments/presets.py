"""The sweeps' sizes, by name (:data:`PRESETS`): ``tiny`` (CI: shows the machinery, not the claims),
``standard`` (a generated 4-object set, 3 seeds, a few epochs), ``converge``, ``converge-large`` and
``converge-paper`` (trained until val is flat) and ``paper`` (the paper's widths). Their history:
docs/notes.md, "Experiments (issue 21)"."""

from __future__ import annotations

import dataclasses

from learn.experiments.specs import CAN, DRILL, HAMMER, PITCHER, PLANE, SKILLET, STANDIN, ExperimentPreset


def _standard_plan(train: int, val: int, test: int, frames: int) -> tuple:
    return tuple((o, s, n, n * frames) for o in (PLANE, SKILLET, PITCHER, DRILL)
                 for s, n in (("train", train), ("val", val), ("test", test)))


def _converge(name: str, data: str, plan: tuple, **kw) -> ExperimentPreset:
    """The standard plan's sweeps on `data` (generated from `plan` when absent), trained until val is
    flat: 40 epochs on a cosine schedule, clipped, stopped after 10 evaluations without a better val KP
    error (``kw`` overrides)."""
    return dataclasses.replace(ExperimentPreset(
        name, "tiny", data, plan, seeds=3, epochs=40, label_stride=7, separate_epochs=10, pretrain=(PLANE,),
        heldout=(SKILLET, PITCHER, DRILL), shots=(1, 5, 10), fewshot_lr=1e-3, fewshot_epochs=20,
        noise=((0, 0), (2, 0.005), (5, 0.01), (10, 0.02), (20, 0.05), (30, 0.1)), noise_seeds=3,
        lr_schedule="cosine", patience=10, max_grad_norm=1.0), **kw)


PRESETS = {
    "tiny": ExperimentPreset("tiny", "tiny", None, seeds=1, epochs=1, separate_epochs=1, shots=(1,),
                             fewshot_epochs=1, noise=((0, 0), (10, 0.02)), noise_seeds=2, label_stride=8,
                             fit_config=(("prior", "smooth"), ("w_smooth", 10.0), ("max_iter", 5),
                                         ("warm_max_iter", 2))),
    "standard": ExperimentPreset(
        "standard", "tiny", "runs/data/synth_standard", _standard_plan(10, 2, 3, 16), seeds=3, epochs=4, label_stride=7,
        separate_epochs=2, pretrain=(PLANE,), heldout=(SKILLET, PITCHER, DRILL), shots=(1, 5, 10),
        fewshot_lr=1e-3, fewshot_epochs=4,
        noise=((0, 0), (2, 0.005), (5, 0.01), (10, 0.02), (20, 0.05), (30, 0.1)), noise_seeds=3),
    "converge": _converge("converge", "runs/data/synth_standard", _standard_plan(10, 2, 3, 16)),
    # 4× the recordings: does more data move the test error? (fit's defaults: its clips need no caps)
    "converge-large": _converge("converge-large", "runs/data/synth_large", _standard_plan(40, 4, 6, 16),
                                fit_config=()),
    # the `paper` synthetic set: its epochs are long and converge-large's val curves flattened early, so
    # fewer epochs and less patience
    "converge-paper": _converge("converge-paper", "runs/data/synth_paper", (), fit_config=(), epochs=12,
                                separate_epochs=4, patience=4, label_stride=10),
    "paper": ExperimentPreset(
        "paper", "paper", "data/synth_paper", (), seeds=3, epochs=30, separate_epochs=10,
        per_object=(PLANE, SKILLET, PITCHER, DRILL), pretrain=(PLANE,),
        heldout=tuple(o for o in (SKILLET, PITCHER, DRILL, HAMMER, CAN, STANDIN + "021_bleach_cleanser",
                                  STANDIN + "006_mustard_bottle")), shots=(1, 5, 10), fewshot_lr=1e-4,
        fewshot_epochs=30, noise=((0, 0), (2, 0.005), (5, 0.01), (10, 0.02), (20, 0.05), (30, 0.1)),
        noise_seeds=5),
}
