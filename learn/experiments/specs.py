"""What an experiment is made of: a run's recipe (:class:`RunSpec`), a table row, an experiment and
the sizes of a sweep (:class:`ExperimentPreset`)."""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

METRICS = ("cp_m", "kp_px", "rotation", "translation_m", "net_force_N", "net_torque_Nm", "finger_force_N")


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


def view_name(row: Row) -> str:
    return f"noise:{row.noise[0]:g},{row.noise[1]:g}" if row.view == "noise" else row.view
