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

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.data.fileio import atomic_write_bytes, atomic_write_json
from forceopt.errors import ForceoptError
from learn.threads import HELP as THREADS_HELP
from learn.threads import apply as set_threads

METRICS = ("cp_m", "kp_px", "rotation", "translation_m", "net_force_N", "net_torque_Nm", "finger_force_N")
HEADERS = {"cp_m": "CP (m)", "kp_px": "KP (px)", "rotation": "rot (1-<q,q>²)", "translation_m": "trans (m)",
           "net_force_N": "net F (N)", "net_torque_Nm": "net τ (N·m)", "finger_force_N": "finger F (N)"}
SHOWN_BASELINES = ("zero_force", "static_hold", "pseudo_label")
EXPERIMENTS = ("tab1", "tab2", "tab3", "tab4", "fig7", "fig8", "grads", "heads", "features", "reverse")

STANDIN = "standin_"
PLANE, SKILLET, PITCHER, DRILL = (STANDIN + n for n in ("072-a_toy_airplane", "027_skillet", "019_pitcher_base",
                                                        "035_power_drill"))
CAN, HAMMER = STANDIN + "005_tomato_soup_can", STANDIN + "048_hammer"


# a run's key names its folder and its record, whose temporary file adds ~30 characters to a name that
# may have at most 255
KEY_MAX = 220


@dataclass(frozen=True)
class RunSpec:
    """One training run (before the seed is chosen it is a row's recipe).

    ``labels``: ``fit`` (``forceopt fit`` pseudo-labels) or ``true`` (the synthetic ground-truth forces
    written as pseudo-labels) for ``regress``; ``init_from``: the run whose best checkpoint this one
    starts from (few-shot); ``shots``: recordings per object (0 = all); ``lr``/``epochs``: overrides."""

    mode: str
    objects: tuple[str, ...] = ()
    seed: int = 0
    grad: str = "exact"
    force_head: str = "wrench"
    backbone: str = "resnet18"
    labels: str | None = None
    init_from: RunSpec | None = None
    shots: int = 0
    lr: float | None = None
    epochs: int | None = None
    reverse: bool = False
    decoder_keypoints: bool = False
    motion: str = "none"
    contact_prior: str = "none"
    fingertips: bool = False
    torque_prior: float = 0.0
    cone_slack: float = 0.0
    motion_window: int = 0
    motion_context: int = 0
    wrench_smooth: float = 0.0
    contact_residual: bool = True
    torque_residual: bool = True
    decoder_contacts: bool = True
    force_plane: str = "free"
    kp_loss: str = "squared"

    @property
    def key(self) -> str:
        """A readable, unique directory name."""
        parts = [self.mode, "+".join(o.removeprefix(STANDIN) for o in self.objects) or "all"]
        # force_head is named unless it is the paper's head, the default when the older records were made
        for name, default in (("grad", "exact"), ("force_head", "paper"), ("backbone", "resnet18"), ("labels", None),
                              ("shots", 0), ("lr", None), ("epochs", None), ("reverse", False),
                              ("decoder_keypoints", False), ("motion", "none"), ("contact_prior", "none"),
                              ("fingertips", False), ("torque_prior", 0.0), ("cone_slack", 0.0),
                              ("motion_window", 0), ("motion_context", 0), ("wrench_smooth", 0.0),
                              ("contact_residual", True), ("torque_residual", True), ("decoder_contacts", True),
                              ("force_plane", "free"), ("kp_loss", "squared")):
            v = getattr(self, name)
            if v != default:
                parts.append(f"{name}={v}")
        if self.init_from is not None:
            parts.append("from=" + hashlib.sha1(self.init_from.key.encode()).hexdigest()[:8])
        body, seed = "-".join(parts).replace("/", "_"), f"-s{self.seed}"
        if len(body) + len(seed) > KEY_MAX:  # the settings' start, then a digest of all of them
            body = body[:KEY_MAX - len(seed) - 11] + "-" + hashlib.sha1(body.encode()).hexdigest()[:10]
        return body + seed

    def with_seed(self, seed: int) -> RunSpec:
        init = None if self.init_from is None else self.init_from.with_seed(seed)
        return dataclasses.replace(self, seed=seed, init_from=init)


@dataclass(frozen=True)
class Row:
    """A table row: ``spec`` over the preset's seeds, read through ``view`` (``test``, ``train``,
    ``separate`` = the joint run's separate stage on test, ``noise`` = test with ``noise`` (deg, m) on the
    initial state). ``group``: rows of a group share baselines (the same objects)."""

    label: str
    spec: RunSpec
    view: str = "test"
    group: str = "all objects"
    noise: tuple[float, float] = (0.0, 0.0)
    x: float | None = None  # position on the figure's x axis (shots, noise level)


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    paper: str  # the paper's numbers (LEARN.md §4) or what it says
    rows: tuple[Row, ...]
    claim: str = ""


@dataclass(frozen=True)
class ExperimentPreset:
    """Sizes of an experiment sweep.

    Attributes:
        learn_preset: ``learn.config`` preset of every run (widths, batch, lr).
        data: dataset root (None = the embedded demo data); ``synth_plan``: (object, split, recordings,
            frames) to generate it from when absent (``forceopt.data.synth.generate``, seed 0).
        seeds: training seeds per row; epochs/separate_epochs: per run (joint = separate stage + joint).
        per_object: objects with their own rows in Tab. 1–2 (beside "all objects").
        pretrain: Fig. 7's pre-training object(s); heldout: its held-out objects; shots: recordings.
        fewshot_lr/fewshot_epochs: fine-tuning (the paper: lr 1e-4).
        noise: Fig. 8's paired (degrees, metres) levels; noise_seeds: draws per level.
        fit_config: ``forceopt.fit.FitConfig`` of the pseudo-labels (the batch caps of results/README.md);
        label_stride: label every label_stride-th clip start of each recording (see :meth:`Runner.labels`).
        lr_schedule, patience, max_grad_norm: every run's (``learn.config.TrainConfig``).
    """

    name: str
    learn_preset: str
    data: str | None
    synth_plan: tuple[tuple[str, str, int, int], ...] = ()
    seeds: int = 1
    epochs: int = 3
    separate_epochs: int = 2
    per_object: tuple[str, ...] = ()
    pretrain: tuple[str, ...] = (HAMMER,)
    heldout: tuple[str, ...] = ()
    shots: tuple[int, ...] = (1,)
    fewshot_lr: float = 1e-3
    fewshot_epochs: int = 3
    noise: tuple[tuple[float, float], ...] = ((0, 0), (5, 0.01), (20, 0.05))
    noise_seeds: int = 2
    fit_config: tuple[tuple[str, object], ...] = (("prior", "smooth"), ("w_smooth", 10.0), ("max_iter", 15),
                                                  ("warm_max_iter", 5))
    label_stride: int = 5
    extra_grads: bool = True
    lr_schedule: str = "constant"
    patience: int = 0
    max_grad_norm: float = 0.0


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
    # the standard data trained until the val curve is flat: 40 epochs on a cosine schedule, clipped,
    # stopped after 10 evaluations without a better val KP error
    "converge": _converge("converge", "runs/data/synth_standard", _standard_plan(10, 2, 3, 16)),
    # the same recipe on 4× the recordings: does more data move the test error?
    # (its pseudo-labels are `forceopt fit`'s defaults: 1–3 s a 10-frame clip here, no caps needed)
    "converge-large": _converge("converge-large", "runs/data/synth_large", _standard_plan(40, 4, 6, 16),
                                fit_config=()),
    # the converge recipe on the `paper` synthetic set (8 stand-ins, 7.3k train clips, `tiny` widths): an
    # epoch here is 6.5× converge-large's, whose val curves were flat after 5–21 epochs
    # (made by `forceopt data synth --preset paper --out runs/data/synth_paper --seed 0`)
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


def experiments(p: ExperimentPreset) -> dict[str, Experiment]:
    """Every experiment of a preset, by name."""
    groups = [("all objects", ())] + [(o.removeprefix(STANDIN), (o,)) for o in p.per_object]
    gt = RunSpec("gt-cp")
    tab1 = []
    for g, objs in groups:
        j = RunSpec("joint", objs)
        tab1 += [Row("L_kp / L_cp (separate)", j, "separate", g), Row("L_kp + L_cp (joint)", j, "test", g)]
    tab2 = [Row("image + CP_gt, L_kp", RunSpec("gt-cp", objs), "test", g) for g, objs in groups]
    tab3 = []
    for label, spec in (("L_kp (simulator in the loop)", gt), ("L_force on forceopt-fit pseudo-labels",
                                                                 RunSpec("regress", labels="fit")),
                        ("L_force on the true forces", RunSpec("regress", labels="true"))):
        tab3 += [Row(f"{label}, train", spec, "train"), Row(f"{label}, test", spec, "test")]
    tab4 = [Row("image (s0 predicted)", RunSpec("init-pose")), Row("image + s0_gt (GT-CP model)", gt)]
    held = p.heldout
    pre = RunSpec("gt-cp", p.pretrain)
    fig7 = []
    for k in p.shots:
        fig7.append(Row(f"{k}-shot, pre-trained", RunSpec("gt-cp", held, init_from=pre, shots=k, lr=p.fewshot_lr,
                                                          epochs=p.fewshot_epochs), x=k))
    kmax = max(p.shots)
    fig7.append(Row(f"{kmax}-shot, no pre-training", RunSpec("gt-cp", held, shots=kmax, lr=p.fewshot_lr,
                                                            epochs=p.fewshot_epochs), x=kmax))
    fig7.append(Row("whole training set", RunSpec("gt-cp", held)))
    fig8 = [Row(f"{d:g}°, {m:g} m", gt, "noise", noise=(float(d), float(m)), x=float(d)) for d, m in p.noise]
    grads = [Row("exact (torch replica)", gt)]
    if p.extra_grads:
        grads += [Row("central FD (paper eq. 2, PyBullet)", RunSpec("gt-cp", grad="central")),
                  Row("authors' one-sided FD (PyBullet)", RunSpec("gt-cp", grad="authors"))]
    heads = [Row("net-wrench head (default)", gt), Row("paper's per-finger head", RunSpec("gt-cp", force_head="paper")),
             Row("friction-cone head", RunSpec("gt-cp", force_head="cone"))]
    feats = [Row("random frozen ResNet18", gt),
             Row("pretrained EfficientNet-Lite0", RunSpec("gt-cp", backbone="efficientnet_lite0")),
             Row("perception oracle: the true 2D keypoints", RunSpec("gt-cp", backbone="oracle")),
             Row("random ResNet18, decoder sees the projected keypoints", RunSpec("gt-cp", decoder_keypoints=True)),
             Row("oracle, decoder sees the projected keypoints", RunSpec("gt-cp", backbone="oracle",
                                                                          decoder_keypoints=True))]
    mom = {"backbone": "moments", "motion": "only"}
    tips = {**mom, "contact_prior": "fingertips", "contact_residual": False}
    recipe = {**tips, "decoder_contacts": False, "cone_slack": 0.01, "torque_prior": 0.1}
    regress_fit = Row("regress on forceopt-fit pseudo-labels, moments, motion only",
                      RunSpec("regress", labels="fit", **mom))
    learns = [Row("joint: moments, motion only, fingertip contacts, soft cones, torque prior",
                  RunSpec("joint", **recipe), "test"),
              regress_fit,
              Row("GT-CP, moments, motion only, torque prior 0.1", RunSpec("gt-cp", **mom, torque_prior=0.1)),
              Row("GT-CP, silhouette moments, motion channels only", RunSpec("gt-cp", **mom)),
              Row("GT-CP, oracle, motion channels only", RunSpec("gt-cp", backbone="oracle", motion="only")),
              Row("GT-CP, perception oracle (true 2D keypoints)", RunSpec("gt-cp", backbone="oracle")),
              Row("GT-CP, motion channels only", RunSpec("gt-cp", motion="only")),
              Row("GT-CP (default head)", gt),
              Row("joint (default heads)", RunSpec("joint"), "test"),
              Row("GT-CP, the paper's per-finger head", RunSpec("gt-cp", force_head="paper"))]
    # the must-show table: the recipe, regress on the fit's labels, the paper's head on the same
    # contacts. On the paper set the motions are slow: the recipe there smooths the motion channels over
    # 7 frames and the wrench over time (chosen on val KP, `learns-core` below it)
    slow = {**recipe, "motion_window": 7, "wrench_smooth": 1e-3}
    # then the windows read 3 frames of the recording past each clip end, the head learns the net force
    # only (its learned torque was worse than none on every object, val and test) and the cones give
    # where the fingertip contacts cannot hold the object (results/learn/diagnosis.md §8)
    stop23 = {**slow, "motion_context": 3, "torque_residual": False, "cone_slack": 0.3, "torque_prior": 0.0}
    # then the force residual stays parallel to the image plane (the depth is where the static hold's error
    # is largest and the silhouette shows none of it), and L_kp is the keypoints' mean distance, not its
    # square: the wrench prior's weight scaled by the loss's gradient ratio at ~10 px (§9)
    paper_set = {**stop23, "force_plane": "image", "kp_loss": "distance", "wrench_smooth": 0.1}
    head_inputs = ("backbone", "motion", "motion_window", "motion_context", "torque_residual", "cone_slack",
                   "force_plane")
    core = [Row("joint: the paper set's recipe (force in the image plane, distance loss)",
                RunSpec("joint", **paper_set), "test"),
            Row("regress on forceopt-fit pseudo-labels, the paper set's recipe's head and inputs",
                RunSpec("regress", labels="fit", **{k: v for k, v in paper_set.items() if k in head_inputs})),
            Row("the paper set's recipe's contacts and inputs, the paper's per-finger head, distance loss",
                RunSpec("joint", **tips, force_head="paper", motion_window=7, motion_context=3, kp_loss="distance"),
                "test"),
            Row("joint: stop 23's recipe (3 frames of context, force only, cone slack 0.3)",
                RunSpec("joint", **stop23), "test"),
            Row("joint: stop 23's recipe, force perpendicular to the camera ray",
                RunSpec("joint", **stop23, force_plane="ray"), "test"),
            Row("joint: stop 23's recipe, force perpendicular to the camera ray, distance loss, wrench smoothness 0.1",
                RunSpec("joint", **{**stop23, "wrench_smooth": 0.1}, force_plane="ray", kp_loss="distance"), "test"),
            Row("regress on forceopt-fit pseudo-labels, stop 23's recipe's head and inputs",
                RunSpec("regress", labels="fit", **{k: v for k, v in stop23.items() if k in head_inputs})),
            Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-3",
                RunSpec("joint", **slow), "test"),
            Row("joint: the recipe, motion smoothed over 7 frames with 3 frames of context",
                RunSpec("joint", **slow, motion_context=3), "test"),
            Row("joint: the recipe, motion smoothed over 9 frames with 4 frames of context",
                RunSpec("joint", **{**slow, "motion_window": 9}, motion_context=4), "test"),
            Row("joint: the recipe (raw differences, no smoothness)", RunSpec("joint", **recipe), "test"),
            Row("joint: the recipe, motion smoothed over 7 frames", RunSpec("joint", **recipe, motion_window=7),
                "test"),
            Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-2",
                RunSpec("joint", **{**slow, "wrench_smooth": 1e-2}), "test"),
            Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-3, torque prior 1",
                RunSpec("joint", **{**slow, "torque_prior": 1.0}), "test"),
            regress_fit,
            Row("stop 23's recipe's contacts and inputs, the paper's per-finger head (squared loss)",
                RunSpec("joint", **tips, force_head="paper", motion_window=7, motion_context=3), "test"),
            Row("the recipe's contacts, the paper's per-finger head", RunSpec("joint", **tips, force_head="paper"),
                "test")]
    # the steps to the recipe, one seed each
    ablate = [Row("joint, moments, motion only", RunSpec("joint", **mom), "test"),
              Row("+ mean-contact prior", RunSpec("joint", **mom, contact_prior="mean"), "test"),
              Row("+ mean-contact prior, annotated fingertips as features",
                  RunSpec("joint", **mom, contact_prior="mean", fingertips=True), "test"),
              # the per-finger head has no split and no wrench: soft cones and the torque prior do not apply
              Row("the fingertip prior, the paper's per-finger head", RunSpec("joint", **tips, force_head="paper"),
                  "test"),
              Row("regress on the true forces, moments, motion only", RunSpec("regress", labels="true", **mom)),
              Row("GT-CP, moments, motion only, torque prior 0.01", RunSpec("gt-cp", **mom, torque_prior=0.01)),
              Row("GT-CP, moments, motion only, torque prior 1", RunSpec("gt-cp", **mom, torque_prior=1.0)),
              Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-3",
                  RunSpec("joint", **slow), "test")]
    rev = [Row("forward clips (GT-CP model)", gt), Row("+ time-reversed clips (the authors')",
                                                         RunSpec("gt-cp", reverse=True))]
    return {
        "learns": Experiment("learns", "Issue 19: does the model beat physics without learning?",
                             "the paper reports no baseline", tuple(learns),
                             "the model beats the static hold (KP, net force, net torque) on held-out clips"),
        "learns-core": Experiment("learns-core", "Issue 19: the recipe, regress and the paper's head",
                                  "the paper reports no baseline", tuple(core),
                                  "the joint recipe beats the static hold (KP, net force, net torque) and the "
                                  "mean contacts on held-out clips"),
        "learns-ablate": Experiment("learns-ablate", "Issue 19: the steps to the joint recipe, one seed each",
                                    "the paper reports no baseline", tuple(ablate),
                                    "each step's effect on the joint model and the torque"),
        "reverse": Experiment("reverse", "Beyond: time-reversed training clips (the authors' augmentation)",
                              "not in the paper (the authors' release adds them; the paper does not say)",
                              tuple(rev)),
        "tab1": Experiment("tab1", "Tab. 1: contact points and keypoints, separate vs joint", "Plane 8.79e-2 | "
                           "109.73 → 7.97e-2 | 99.89; All 6.83e-2 | 104.57 px → 6.71e-2 | 99.38 px (CP | KP)",
                           tuple(tab1), "(a) joint < separate on CP and KP"),
        "tab2": Experiment("tab2", "Tab. 2: ground-truth contact points as input", "All 102.40 px | 0.237 | 0.273; "
                           "Plane 104.33 | 0.134 | 0.199", tuple(tab2)),
        "tab3": Experiment("tab3", "Tab. 3: simulator in the loop vs L_force regression", "L_kp train 55.96 / "
                           "test 105.60 px; L_force train 59.86 / test 185.33 px (plane)", tuple(tab3),
                           "(b) the simulator-in-the-loop model generalises, L_force regression does not"),
        "tab4": Experiment("tab4", "Tab. 4: predicting the initial state", "plane: s0 predicted 135.80 px | 0.160 "
                           "| 0.496; with s0_gt 128.55 | 0.174 | 0.329", tuple(tab4)),
        "fig7": Experiment("fig7", "Fig. 7: few-shot on held-out objects", "no numbers; 1-shot pre-trained ≈ "
                           "10-shot without pre-training", tuple(fig7),
                           "(c) pre-training helps few-shot"),
        "fig8": Experiment("fig8", "Fig. 8: initial-pose noise (GT-CP model)", "no numbers; KP error grows with the "
                           "noise", tuple(fig8), "(d) error grows with initial-pose noise"),
        "grads": Experiment("grads", "Beyond: exact vs central vs authors' gradients", "not in the paper (it used "
                            "one-sided FD, 0.12 s per call)", tuple(grads)),
        "heads": Experiment("heads", "Beyond: net-wrench vs per-finger vs friction-cone force head", "not in the "
                            "paper (its head is the per-finger one)", tuple(heads)),
        "features": Experiment("features", "Beyond: random vs pretrained frozen features", "not in the paper "
                               "(ImageNet ResNet18)", tuple(feats)),
    }


# ---------------------------------------------------------------------------------------------- runs
@dataclass
class Runner:
    """Trains and evaluates runs of one preset under ``root`` (``<out>/<preset>``)."""

    preset: ExperimentPreset
    root: Path
    progress: bool = True
    _data: Path | None = field(default=None, init=False)

    def data(self) -> Path | None:
        """The preset's dataset (generated on first use when it has a synth plan)."""
        p = self.preset
        if p.data is None:
            return None
        root = Path(p.data)
        if not (root / "synthetic" / "config.json").is_file():
            if not p.synth_plan:
                raise ForceoptError(f"preset {p.name}: dataset {root} is missing; make it with "
                                    f"`forceopt data synth --preset paper --out {root} --seed 0`")
            from forceopt.data.synth import generate
            from forceopt.data.synth.config import SplitPlan

            plan = tuple(SplitPlan(o, s, n, f) for o, s, n, f in p.synth_plan)
            generate("demo", seed=0, out=root, plan=plan, min_frames=min(f // n for _, _, n, f in p.synth_plan),
                     progress=self.progress)
        return root

    def config(self, spec: RunSpec):
        from learn import config as C

        cfg = C.preset(self.preset.learn_preset, spec.mode)
        train = dataclasses.replace(cfg.train, seed=spec.seed, epochs=spec.epochs or self.preset.epochs,
                                    separate_epochs=self.preset.separate_epochs, lr=spec.lr or cfg.train.lr,
                                    eval_every=1, lr_schedule=self.preset.lr_schedule,
                                    patience=self.preset.patience, max_grad_norm=self.preset.max_grad_norm)
        return cfg.replace(
            data=dataclasses.replace(cfg.data, objects=spec.objects, reverse=spec.reverse,
                                     motion_context=spec.motion_context),
            model=dataclasses.replace(cfg.model, force_head=spec.force_head, decoder_keypoints=spec.decoder_keypoints,
                                      motion=spec.motion, motion_window=spec.motion_window,
                                      contact_prior=spec.contact_prior,
                                      cone_slack=spec.cone_slack, contact_residual=spec.contact_residual,
                                      torque_residual=spec.torque_residual, force_plane=spec.force_plane,
                                      decoder_contacts=spec.decoder_contacts),
            backbone=dataclasses.replace(cfg.backbone, name=spec.backbone, fingertips=spec.fingertips),
            loss=dataclasses.replace(cfg.loss, torque_prior=spec.torque_prior, wrench_smooth=spec.wrench_smooth,
                                     kp=spec.kp_loss),
            sim=dataclasses.replace(cfg.sim, grad=spec.grad), train=train)

    def run_dir(self, spec: RunSpec) -> Path:
        return self.root / "runs" / spec.key

    def record_path(self, spec: RunSpec) -> Path:
        return self.root / "records" / f"{spec.key}.json"

    def command(self, spec: RunSpec) -> str:
        """The ``learn.train`` command equivalent to the run (the runner also sets eval_every = 1, which
        the CLI leaves at the preset's value)."""
        cfg = self.config(spec)
        c = [f"python -m learn.train --mode {spec.mode} --preset {self.preset.learn_preset}",
             f"--seed {spec.seed} --epochs {cfg.train.epochs}"]
        if spec.mode == "joint":
            c.append(f"--separate-epochs {cfg.train.separate_epochs}")
        if self.preset.data:
            c.append(f"--data {self.preset.data}")
        if spec.objects:
            c.append("--objects " + ",".join(spec.objects))
        if spec.reverse:
            c.append("--reverse")
        if spec.decoder_keypoints:
            c.append("--decoder-keypoints")
        if spec.fingertips:
            c.append("--fingertips")
        if not spec.contact_residual:
            c.append("--no-contact-residual")
        if not spec.decoder_contacts:
            c.append("--no-decoder-contacts")
        if not spec.torque_residual:
            c.append("--no-torque-residual")
        for flag, v, d in (("--grad", spec.grad, "exact"), ("--force-head", spec.force_head, "wrench"),
                           ("--backbone", spec.backbone, "resnet18"), ("--shots", spec.shots, 0),
                           ("--lr", spec.lr, None), ("--motion", spec.motion, "none"),
                           ("--contact-prior", spec.contact_prior, "none"), ("--torque-prior", spec.torque_prior, 0.0),
                           ("--cone-slack", spec.cone_slack, 0.0), ("--motion-window", spec.motion_window, 0),
                           ("--motion-context", spec.motion_context, 0), ("--wrench-smooth", spec.wrench_smooth, 0.0),
                           ("--kp-loss", spec.kp_loss, "squared"), ("--force-plane", spec.force_plane, "free")):
            if v != d:
                c.append(f"{flag} {v}")
        for flag, v, d in (("--lr-schedule", cfg.train.lr_schedule, "constant"), ("--patience", cfg.train.patience, 0),
                           ("--max-grad-norm", cfg.train.max_grad_norm, 0.0)):
            if v != d:
                c.append(f"{flag} {v}")
        if spec.init_from is not None:
            c.append(f"--init-from {self.run_dir(spec.init_from) / 'ckpt_best.pt'}")
        if spec.labels:
            c.append(f"--pseudo-labels {self.labels(spec.labels, create=False)}")
        c.append(f"--out {self.root / 'runs'} --name {spec.key}")
        return " ".join(c) + "  # and val every epoch (eval_every=1)"

    # -- pseudo-labels
    def labels(self, kind: str, create: bool = True) -> Path:
        """``fit``: :func:`forceopt.fit.fit_sequence` (``forceopt fit``'s pipeline, the preset's
        ``fit_config``) on every ``label_stride``-th train clip start of each recording — clips overlap at
        stride 1, and a fit costs seconds on 2 cores, so the whole split is out of reach here; the regress
        model trains on the labelled clips only. ``true``: the synthetic ground-truth forces of the same
        clips, in the same file format. Resumable: one file per fitted clip, merged at the end."""
        out = self.root / "labels" / kind
        path = out / "pseudo_labels_train.json"
        if not create or path.is_file():
            return path
        from forceopt.data.pseudo_labels import read_pseudo_labels, write_pseudo_labels
        from learn.config import DataConfig
        from learn.data import ClipDataset

        ds = ClipDataset(self.data(), "train", DataConfig(), load_frames=False)
        chosen = [s for s in ds.sequences if int(s.meta["start_frame"]) % self.preset.label_stride == 0]
        if kind == "true":
            write_pseudo_labels(path, {tuple(s.timestamps): s.gt_forces for s in chosen if s.gt_forces is not None})
            return path
        from tqdm import tqdm

        from forceopt.fit import FitConfig, fit_sequence

        cfg = FitConfig(**dict(self.preset.fit_config))
        labels = {}
        for s in tqdm(chosen, desc="pseudo-labels (forceopt fit)", unit="clip", disable=not self.progress):
            one = out / "clips" / (hashlib.sha1(s.id.encode()).hexdigest()[:16] + ".json")
            if not one.is_file():
                r = fit_sequence(s, cfg)
                if not np.isfinite(r.forces).all():  # a failed fit leaves its clip unlabelled
                    continue
                write_pseudo_labels(one, {tuple(r.timestamps): r.forces})
            labels.update(read_pseudo_labels(one))
        if not labels:
            raise ForceoptError("pseudo-labels: every forceopt fit failed")
        write_pseudo_labels(path, labels)
        return path

    # -- one run
    def ensure(self, spec: RunSpec, views: set) -> dict:
        """The run's record, training / evaluating only what is missing (views: ``train``,
        ``separate``, ``noise:D,M``; ``test`` always)."""
        rec_path = self.record_path(spec)
        rec = read_record(rec_path)
        missing = {v for v in views if v != "test"} - set(rec["views"]) if rec else None
        if rec is not None and not missing:
            return rec
        from learn.training import run

        run_dir = self.run_dir(spec)
        cfg = self.config(spec)
        if rec is None:
            init = None
            if spec.init_from is not None:
                init = self.run_dir(spec.init_from) / "ckpt_best.pt"
                self.ensure(spec.init_from, set())
            pseudo = self.labels(spec.labels) if spec.labels else None
            t0 = time.perf_counter()
            test = run(cfg, self.data(), run_dir, pseudo, resume=True, init_from=init, shots=spec.shots,
                       progress=self.progress)
            seconds = time.perf_counter() - t0
            status = json.loads((run_dir / "status.json").read_text())
            rec = {"key": spec.key, "spec": _spec_dict(spec), "command": self.command(spec),
                   "config_digest": digest(cfg), "config": cfg.to_dict(), "seconds": seconds,
                   "seconds_note": "wall time of learn.train.run this sitting (training + evaluation; "
                                   "a resumed run counts only its last sitting)",
                   "best_epoch": status.get("best_epoch"),
                   "views": {"test": {"model": test["model"]["overall"], "per_object": test["model"]["per_object"],
                                      "baselines": {k: v["overall"] for k, v in test["baselines"].items()},
                                      "dropped_nonfinite": test["dropped_nonfinite"]}}}
            missing = {v for v in views if v != "test"}
        for v in sorted(missing):
            rec["views"][v] = self._view(spec, v)
        atomic_write_json(rec_path, rec)
        return rec

    def _view(self, spec: RunSpec, view: str) -> dict:
        from learn.evaluation import evaluate_model
        from learn.training import load_for_evaluation

        run_dir = self.run_dir(spec)
        if view == "separate":
            ev = json.loads((run_dir / "separate" / "eval_test.json").read_text())
            return {"model": ev["model"]["overall"], "baselines": {k: v["overall"] for k, v in ev["baselines"].items()}}
        if view == "train":
            from learn.evaluation import evaluate_baselines

            ctx = load_for_evaluation(run_dir, self.data(), "train")
            summary, dropped = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            # the train clips are the only ones with pseudo-labels: the replay baseline lives here
            base = evaluate_baselines(ctx.dataset, ctx.sim, ctx.camera, ctx.train_contacts)
            return {"model": summary["overall"], "dropped_nonfinite": dropped,
                    "baselines": {k: v["overall"] for k, v in base.items()}}
        if view.startswith("noise:"):
            deg, met = (float(x) for x in view.removeprefix("noise:").split(","))
            ctx = load_for_evaluation(run_dir, self.data(), "test")
            draws = [evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera,
                                    init_noise=(deg, met), seed=s)[0]["overall"]
                     for s in range(self.preset.noise_seeds)]
            keys = [k for k in METRICS if all(k in d for d in draws)]
            return {"model": {k: float(np.mean([d[k] for d in draws])) for k in keys},
                    "draws": draws, "degrees": deg, "metres": met}
        raise ForceoptError(f"unknown view {view!r}")


def read_record(path: Path) -> dict | None:
    """A run's record, or None when there is none — or when it is torn or not a record (records are
    written atomically, so that is damage from outside): said on stderr, and the run's record is then
    rebuilt from its run folder (which resumes; a finished run only re-evaluates)."""
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
        if isinstance(rec, dict) and isinstance(rec.get("views"), dict):
            return rec
    except (ValueError, UnicodeDecodeError):
        pass
    print(f"learn.experiments: warning: {path} is not a readable run record; rebuilding it", file=sys.stderr)
    return None


def _spec_dict(spec: RunSpec) -> dict:
    d = dataclasses.asdict(spec)
    d["objects"] = list(spec.objects)
    return d


def digest(cfg) -> str:
    """16 hex digits of the resolved config (what makes a run what it is)."""
    return hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]


def view_name(row: Row) -> str:
    return f"noise:{row.noise[0]:g},{row.noise[1]:g}" if row.view == "noise" else row.view


# ---------------------------------------------------------------------------------------------- tables
def mean_ci(values) -> tuple[float, float, int]:
    """(mean, half-width of the 95 % t-interval, n) of the finite values; half-width NaN for n < 2."""
    from scipy import stats

    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    n = len(v)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(v[0]), float("nan"), 1
    return float(v.mean()), float(stats.t.ppf(0.975, n - 1) * v.std(ddof=1) / np.sqrt(n)), n


def fmt(m: float, h: float) -> str:
    if not np.isfinite(m):
        return "–"

    def f(x):
        return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"
    if np.isfinite(h) and h <= 1e-9 * max(1.0, abs(m)):  # identical over seeds (a baseline): rounding noise
        return f"{f(m)} ± 0"
    return f(m) if not np.isfinite(h) else f"{f(m)} ± {f(h)}"


def summarize_rows(exp: Experiment, records: dict[str, dict], seeds: int) -> list[dict]:
    """One dict per table line (the rows, then each group's baselines): label, group, n seeds, per
    metric (mean, ci) over seeds, x, and seconds (mean) for the gradient comparison."""
    out = []
    for row in exp.rows:
        recs = [records.get(row.spec.with_seed(s).key) for s in range(seeds)]
        recs = [r for r in recs if r is not None]
        vals = [r["views"].get(view_name(row), {}).get("model", {}) for r in recs]
        out.append({"label": row.label, "group": row.group, "kind": "model", "x": row.x, "n": len(vals),
                    "metrics": {k: mean_ci([v.get(k) for v in vals]) for k in METRICS},
                    "seconds": mean_ci([r["seconds"] for r in recs])})

    def baseline_row(label: str, group: str, vals: list[dict]) -> dict:
        return {"label": label, "group": group, "kind": "baseline", "x": None, "n": len(vals),
                "metrics": {k: mean_ci([v.get(k) for v in vals]) for k in METRICS}}

    def first_per_seed(rows: list[Row], pick) -> list[dict]:
        """One baseline value per seed (baselines do not depend on it): from the first run that has it."""
        vals = []
        for s in range(seeds):
            for r in rows:
                rec = records.get(r.spec.with_seed(s).key)
                v = pick(rec["views"]) if rec else None
                if v is not None:
                    vals.append(v)
                    break
        return vals

    for group in dict.fromkeys(r.group for r in exp.rows):
        rows = [r for r in exp.rows if r.group == group]
        for b in SHOWN_BASELINES:
            vals = first_per_seed(rows, lambda views, b=b: views["test"]["baselines"].get(b))
            if vals:
                out.append(baseline_row(f"baseline: {b.replace('_', ' ')}", group, vals))
            else:  # pseudo-label replay: labels exist for the train clips only, so its row is the train view's
                vals = first_per_seed(rows, lambda views, b=b: views.get("train", {}).get("baselines", {}).get(b))
                if vals:
                    out.append(baseline_row(f"baseline: {b.replace('_', ' ')}, train", group, vals))
    return out


def paired(records: dict, a: Row, b: Row, metric: str, seeds: int) -> tuple[float, float, int]:
    """mean ± 95 % t-interval over seeds of (a − b) for ``metric``, paired by training seed."""
    d = []
    for s in range(seeds):
        ra, rb = records.get(a.spec.with_seed(s).key), records.get(b.spec.with_seed(s).key)
        if ra is None or rb is None:
            continue
        va = ra["views"].get(view_name(a), {}).get("model", {}).get(metric)
        vb = rb["views"].get(view_name(b), {}).get("model", {}).get(metric)
        if va is not None and vb is not None:
            d.append(va - vb)
    return mean_ci(d)


def verdicts(exp: Experiment, records: dict, seeds: int) -> list[dict]:
    """The claim's comparisons (a − b < 0 is the claim), paired by seed: ``held`` when the 95 % interval of
    the difference lies below 0, ``refuted`` above 0, otherwise ``not shown`` (or ``not run``)."""
    rows = {(r.label, r.group): r for r in exp.rows}
    pairs = []
    if exp.name == "tab1":
        for g in dict.fromkeys(r.group for r in exp.rows):
            for m in ("cp_m", "kp_px"):
                pairs.append((f"joint − separate, {m}, {g}", rows[("L_kp + L_cp (joint)", g)],
                              rows[("L_kp / L_cp (separate)", g)], m))
    elif exp.name == "tab3":
        lkp, lf = "L_kp (simulator in the loop)", "L_force on forceopt-fit pseudo-labels"
        pairs.append(("L_kp − L_force(fit), test kp_px", rows[(f"{lkp}, test", "all objects")],
                      rows[(f"{lf}, test", "all objects")], "kp_px"))
        pairs.append(("L_kp − L_force(true forces), test kp_px", rows[(f"{lkp}, test", "all objects")],
                      rows[("L_force on the true forces, test", "all objects")], "kp_px"))
    elif exp.name == "fig7":
        scratch = next(r for r in exp.rows if "no pre-training" in r.label)
        for r in exp.rows:
            if r.label.endswith("pre-trained"):
                pairs.append((f"{r.label} − {scratch.label}, kp_px", r, scratch, "kp_px"))
    elif exp.name == "fig8":
        lo, hi = exp.rows[0], exp.rows[-1]
        for m in ("kp_px", "rotation", "translation_m"):
            pairs.append((f"({lo.label}) − ({hi.label}), {m}", lo, hi, m))
    out = []
    for what, a, b, m in pairs:
        mean, h, n = paired(records, a, b, m, seeds)
        verdict = ("not run" if n == 0 else "one seed: no interval" if n == 1 else
                   "held" if mean + h < 0 else "refuted" if mean - h > 0 else "not shown")
        out.append({"comparison": what, "mean": mean, "ci95": h, "n": n, "verdict": verdict})
    return out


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


def plot(exp: Experiment, lines: list[dict], path: Path) -> None:
    """KP error (and net-force error where there are forces) per row, with 95 % intervals."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


def views_needed(exps) -> dict[RunSpec, set]:
    """Every run (without seed) of the experiments with the views read from it, in first-seen order."""
    need: dict[RunSpec, set] = {}
    for e in exps:
        for r in e.rows:
            need.setdefault(r.spec, set()).add(view_name(r))
    return need


def run_preset(preset: ExperimentPreset, only: tuple[str, ...] = (), seeds: int | None = None,
               out: Path = Path("runs/learn/experiments"), results: Path | None = None,
               progress: bool = True, command: str | None = None, train: bool = True) -> dict[str, Path]:
    """Run (or resume) the experiments and write their JSON / MD / PNG into ``results`` (default
    ``<out>/<preset>/results``); returns {name: json path}. ``train=False``: only tabulate the runs that
    already have a record."""
    seeds = preset.seeds if seeds is None else seeds
    if seeds < 1:
        raise ForceoptError(f"--seeds: must be >= 1, got {seeds}")
    all_exps = experiments(preset)
    unknown = set(only) - set(all_exps)
    if unknown:
        raise ForceoptError(f"--only: unknown experiments {sorted(unknown)}; choose from {', '.join(all_exps)}")
    exps = [all_exps[n] for n in (only or all_exps)]
    runner = Runner(preset, Path(out) / preset.name, progress)
    results = runner.root / "results" if results is None else Path(results)
    command = command or f"python -m learn.experiments --preset {preset.name} --seeds {seeds}" + \
        (f" --only {','.join(only)}" if only else "")
    need = views_needed(exps)
    records: dict[str, dict] = {}
    from tqdm import tqdm

    # claim by claim: every seed of an experiment's runs before the next experiment, so a sitting that is
    # cut off leaves whole experiments (with their intervals) rather than one seed of everything
    todo = list({spec.with_seed(s).key: (spec.with_seed(s), need[spec]) for e in exps for s in range(seeds)
                 for spec in dict.fromkeys(r.spec for r in e.rows)}.values())
    written = {}
    for spec, views in tqdm(todo, desc=f"experiments {preset.name}", unit="run", disable=not progress):
        if not train:
            rec = read_record(runner.record_path(spec))
            if rec is not None:
                records[spec.key] = rec
            continue
        try:
            records[spec.key] = runner.ensure(spec, views)
        except ForceoptError as e:  # a failed run is recorded and the sweep goes on
            print(f"learn.experiments: run {spec.key} failed: {e}", file=sys.stderr)
        # tables are rewritten after every run, so a sitting that is cut off leaves its results behind
        written = write_results(exps, records, preset, seeds, results, command, runner) if train else {}
    return written if train else write_results(exps, records, preset, seeds, results, command, runner)


def write_results(exps, records, preset, seeds, results: Path, command: str, runner: Runner) -> dict[str, Path]:
    results.mkdir(parents=True, exist_ok=True)
    written = {}
    for e in exps:
        lines = summarize_rows(e, records, seeds)
        runs = {}
        for r in e.rows:
            for s in range(seeds):
                key = r.spec.with_seed(s).key
                if key in records:
                    runs[key] = {k: records[key][k] for k in ("command", "config_digest", "seconds", "best_epoch",
                                                            "spec", "views")}
        todo = sorted({r.spec.with_seed(s).key for r in e.rows for s in range(seeds)} - set(runs))
        doc = {"experiment": e.name, "title": e.title, "preset": preset.name, "seeds": seeds, "command": command,
               "paper": e.paper, "claim": e.claim, "runs": runs, "not_run": todo,
               "rows": [{**ln, "metrics": {k: {"mean": v[0], "ci95": v[1], "n": v[2]}
                                           for k, v in ln["metrics"].items()},
                         **({"seconds": {"mean": ln["seconds"][0], "ci95": ln["seconds"][1]}} if "seconds" in ln
                            else {})} for ln in lines]}
        from learn.training import _clean

        checks = verdicts(e, records, seeds)
        doc["claim_check"] = checks
        atomic_write_json(results / f"{e.name}.json", _clean(doc))
        md = markdown(e, lines, preset, command, checks)
        if todo:
            md += f"\nNot run yet: {len(todo)} of {len(todo) + len(runs)} runs.\n"
        atomic_write_bytes(results / f"{e.name}.md", md.encode())
        plot(e, lines, results / f"{e.name}.png")
        written[e.name] = results / f"{e.name}.json"
    return written


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m learn.experiments", description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="tiny", help=f"one of {', '.join(PRESETS)}")
    p.add_argument("--only", default=None, help=f"comma-separated experiments ({', '.join(EXPERIMENTS)})")
    p.add_argument("--seeds", type=int, default=None, help="training seeds per row (default: the preset's)")
    p.add_argument("--out", default="runs/learn/experiments", help="parent of the runs and records")
    p.add_argument("--results", default=None, help="where the tables go (default: <out>/<preset>/results; "
                   "the committed ones: results/learn for standard, results/learn/tiny for tiny)")
    p.add_argument("--tables-only", action="store_true", help="tabulate the finished runs; train nothing")
    p.add_argument("--threads", type=int, default=None, help=THREADS_HELP)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)

    def body() -> int:
        if args.preset not in PRESETS:
            raise ForceoptError(f"--preset: unknown {args.preset!r}; choose one of {', '.join(PRESETS)}")
        only = tuple(x for x in (args.only or "").split(",") if x)
        preset = PRESETS[args.preset]
        from learn.config import preset as learn_preset

        widths = learn_preset(preset.learn_preset, "joint")  # every run of a sweep has the preset's widths
        set_threads(args.threads, widths.train.batch_size, widths.model.hidden)
        seeds = preset.seeds if args.seeds is None else args.seeds
        # the tables record the command that rewrites them, --results included
        command = f"python -m learn.experiments --preset {preset.name} --seeds {seeds}" + \
            (f" --only {','.join(only)}" if only else "") + (f" --results {args.results}" if args.results else "")
        written = run_preset(preset, only, args.seeds, Path(args.out), args.results and Path(args.results),
                             progress=not args.no_progress, command=command, train=not args.tables_only)
        print(json.dumps({k: str(v) for k, v in written.items()}, sort_keys=True))
        return 0

    return run_guarded("learn.experiments", body)


if __name__ == "__main__":
    sys.exit(main())
