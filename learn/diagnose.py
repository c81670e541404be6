"""``python -m learn.diagnose``: why a model does or does not learn (issue 19's diagnosis), as JSON.

Two measurements on one batch of train clips, through the same model, simulator layer and loss as
training (``learn.training.build``):

- **overfit**: Adam on that one batch until its KP error is ≤ ``--target`` × the static hold's on the same
  clips (or ``--steps`` steps): can the model fit anything at all?
- **gradients** through the rollout, after the overfit: per simulated step t, ‖∂L/∂(head output)_t‖ and
  ‖∂L/∂state_t‖, and per parameter group ‖∂L/∂θ‖, with the exact gradient (the torch replica) and with
  central finite differences of PyBullet (the paper's eq. 2), and their relative difference.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass

import numpy as np
import torch

from forceopt.cli.common import add_config_flags, add_dataclass_args, dataclass_from_args, flag
from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.configflags import apply, field_flags, given
from forceopt.metrics import kp_error_px
from learn import baselines as bl
from learn.config import LearnConfig, preset
from learn.data import collate
from learn.features import batch_features
from learn.losses import compute_loss, project_keypoints
from learn.simulate import SimLayer
from learn.threads import HELP as THREADS_HELP
from learn.threads import apply as set_threads


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose` measured (px at 1920×1080; gradient norms in the loss's units)."""

    static_hold_kp_px: float
    start_kp_px: float
    kp_px_by_step: list[tuple[int, float]]
    reached_target_at: int | None
    grad_per_step: dict[str, list[float]]
    grad_per_group: dict[str, dict[str, float]]
    exact_vs_central_rel: float


def _kp_px(states, batch, objects, camera) -> float:
    """Mean over the batch's visible keypoints of frames 1.. of the reprojection error, px (the batch's
    clips side by side as one clip's keypoints, for :func:`forceopt.metrics.kp_error_px`)."""
    px = project_keypoints(states, objects.keypoints[batch.object_index], camera)

    def frames_first(x):
        return x.transpose(0, 1).reshape(x.shape[1], -1, *x.shape[3:]).numpy()

    return kp_error_px(frames_first(px), frames_first(batch.keypoints_px), frames_first(batch.visible))


def _rollout_grads(ctx, batch, features, grad: str) -> tuple[dict[str, list[float]], dict[str, float], torch.Tensor]:
    """‖∂L/∂raw_t‖ and ‖∂L/∂state_t‖ per step, ‖∂L/∂θ‖ per parameter group, the flat parameter gradient."""
    sim = SimLayer(dataclasses.replace(ctx.config.sim, grad=grad, h_force=1e-3, h_contact=1e-3, h_state=1e-4),
                   ctx.sim.objects, ctx.sim.sim_config)
    model = ctx.model
    model.zero_grad()
    raws, states = [], []
    unroll = model.decoder.unroll

    def watched(enc):
        step = unroll(enc)

        def s(t, state, contacts_r, hc, extra=None):
            if state.requires_grad:  # the initial state is data
                state.retain_grad()
            states.append(state)
            raw, hc = step(t, state, contacts_r, hc, extra)
            raw.retain_grad()
            raws.append(raw)
            return raw, hc
        return s

    model.decoder.unroll = watched
    try:
        pred = model(batch, features, sim)
    finally:
        del model.decoder.unroll
    compute_loss(pred, batch, sim.objects, ctx.camera, ctx.config.mode, ctx.config.loss).total.backward()
    per_step = {"head_output": [float(r.grad.norm()) if r.grad is not None else 0.0 for r in raws],
                "state": [float(s.grad.norm()) if s.grad is not None else 0.0 for s in states]}
    groups: dict[str, float] = {}
    for name, p in model.named_parameters():
        if p.grad is not None:
            key = ".".join(name.split(".")[:2])
            groups[key] = float(np.hypot(groups.get(key, 0.0), float(p.grad.norm())))
    flat = torch.cat([p.grad.flatten().double() for p in model.parameters() if p.grad is not None])
    return per_step, groups, flat


def diagnosis_config(mode: str = "gt-cp") -> LearnConfig:
    """The tiny model the diagnosis trains by default: the ``tiny`` preset for ``mode``, seed 0."""
    cfg = preset("tiny", mode)
    return cfg.replace(train=dataclasses.replace(cfg.train, seed=0))


def diagnose(cfg: LearnConfig | str = "gt-cp", data=None, clips: int = 16, steps: int = 300,
             target: float = 0.25) -> Diagnosis:
    """The two measurements (module docstring) on the first ``clips`` train clips of ``data``, for the
    model of ``cfg`` (a LearnConfig, or a mode: :func:`diagnosis_config`), trained at its ``train.lr``
    with its ``train.seed``."""
    from learn import training as T

    if isinstance(cfg, str):
        cfg = diagnosis_config(cfg)
    mode, lr, seed = cfg.mode, cfg.train.lr, cfg.train.seed
    ctx = T.build(cfg, data, progress=False)
    g = torch.Generator().manual_seed(seed)
    rows = torch.randperm(len(ctx.train), generator=g)[:clips].tolist()
    batch = collate([ctx.train[i] for i in rows])
    features = batch_features(ctx.backbone, ctx.train_table, batch).float()
    with torch.no_grad():
        _, sh_states, _ = bl.static_hold(batch, ctx.sim.objects, ctx.sim)
    hold = _kp_px(sh_states, batch, ctx.sim.objects, ctx.camera)
    opt = torch.optim.Adam(ctx.model.parameters(), lr=lr)
    ctx.model.train()
    history, reached = [], None
    for step in range(steps + 1):
        pred = ctx.model(batch, features, ctx.sim)
        kp = _kp_px(pred.states.detach(), batch, ctx.sim.objects, ctx.camera)
        if step % 10 == 0 or kp <= target * hold:
            history.append((step, kp))
        if kp <= target * hold:
            reached = step
            break
        if step == steps:
            break
        opt.zero_grad()
        compute_loss(pred, batch, ctx.sim.objects, ctx.camera, mode, cfg.loss).total.backward()
        opt.step()
    ctx.model.eval()
    per_step, groups, flats = {}, {}, {}
    for grad in ("exact", "central"):
        ps, gr, flats[grad] = _rollout_grads(ctx, batch, features, grad)
        per_step.update({f"{k}_{grad}": v for k, v in ps.items()})
        groups[grad] = gr
    rel = float((flats["exact"] - flats["central"]).norm() / flats["exact"].norm().clamp_min(1e-300))
    return Diagnosis(hold, history[0][1], history, reached, per_step, groups, rel)


@dataclass(frozen=True)
class DiagnoseCommand:
    """``python -m learn.diagnose``'s own flags; the model's are LearnConfig's (one flag per field)."""

    data: str | None = flag(None, "dataset root (default: the embedded demo data)")
    clips: int = flag(16, "train clips the model overfits")
    steps: int = flag(300, "Adam steps at most")
    target: float = flag(0.25, "stop at this fraction of the static hold's KP")
    threads: int | None = flag(None, THREADS_HELP)


def main(argv=None) -> int:
    flags = field_flags(LearnConfig, diagnosis_config())
    p = OneLineParser(prog="python -m learn.diagnose", description=__doc__.split("\n\n")[0])
    add_dataclass_args(p, DiagnoseCommand)
    add_config_flags(p, flags, ("mode", "model.force_head", "backbone.name", "train.lr", "train.seed"),
                     "the model (LearnConfig)")
    args = p.parse_args(argv)

    def body() -> int:
        cmd = dataclass_from_args(DiagnoseCommand, args)
        values = given(args)
        mode = values.pop(("mode",), "gt-cp")
        if mode not in ("gt-cp", "joint"):
            from forceopt.errors import ForceoptError

            raise ForceoptError(f"--mode: {mode!r}; the diagnosis trains the closed-loop decoder: gt-cp or joint")
        cfg = apply(diagnosis_config(mode), values)
        set_threads(cmd.threads, cfg.train.batch_size, cfg.model.hidden)
        d = diagnose(cfg, cmd.data, cmd.clips, cmd.steps, cmd.target)
        print(json.dumps({"mode": mode, "force_head": cfg.model.force_head, "backbone": cfg.backbone.name,
                          **dataclasses.asdict(d)}, sort_keys=True))
        return 0

    return run_guarded("learn.diagnose", body)


if __name__ == "__main__":
    sys.exit(main())
