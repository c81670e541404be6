"""Evaluate a checkpoint: ``python -m learn.evaluate --checkpoint C --split test [--init-noise DEG,M
--seeds 5] --json`` prints one JSON object (the model's metrics per object and overall, beside the
baselines: zero force, static hold, pseudo-label replay, mean contact points).

``--init-noise DEG,M`` (Fig. 8): the initial state given to the network *and* the simulator is rotated by
exactly DEG degrees about a uniform random axis and moved by exactly M metres in a uniform random
direction, per clip, for each of ``--seeds`` seeds; the output holds mean ± sd over seeds.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.errors import ForceoptError
from forceopt.geometry.rotations import quat_multiply, rotvec_to_unitquat
from learn import baselines as bl
from learn.data import ClipBatch, collate
from learn.features import batch_features
from learn.losses import project_keypoints
from learn.metrics import ClipMetrics, clip_metrics, summarize


def batches(dataset, batch_size: int):
    """The dataset in order, as ClipBatches."""
    for i in range(0, len(dataset), batch_size):
        yield collate([dataset[j] for j in range(i, min(len(dataset), i + batch_size))])


def perturb_state0(batch: ClipBatch, degrees: float, metres: float, rng: np.random.Generator) -> ClipBatch:
    """Rotate every clip's initial pose by exactly ``degrees`` about a uniform random axis (world frame)
    and translate it by exactly ``metres`` in a uniform random direction."""
    b = len(batch)
    axis = rng.normal(size=(b, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    d = rng.normal(size=(b, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    s = batch.state0.numpy().copy()
    s[:, 3:7] = quat_multiply(rotvec_to_unitquat(axis * np.deg2rad(degrees)), s[:, 3:7])
    s[:, :3] += metres * d
    return batch.with_(state0=torch.tensor(s))


def _clip_rows(batch, objects, camera, states, contacts, forces, predicted_contacts) -> list[ClipMetrics]:
    px = project_keypoints(states, objects.keypoints[batch.object_index], camera).numpy() if states is not None else None
    rows = []
    for i in range(len(batch)):
        gt = bool(batch.has_gt[i])
        rows.append(clip_metrics(
            batch.ids[i], objects.names[int(batch.object_index[i])],
            sim_px=None if px is None else px[i], annotated_px=batch.keypoints_px[i].numpy(),
            visible=batch.visible[i].numpy(), states=None if states is None else states[i].numpy(),
            poses=batch.poses[i].numpy(),
            contacts=None if contacts is None else contacts[i].numpy(),
            gt_contacts=batch.contacts[i].numpy() if (predicted_contacts or forces is not None) else None,
            forces=None if (forces is None or not gt) else forces[i].numpy(),
            gt_forces=batch.gt_forces[i].numpy() if gt else None,
            gt_states=batch.gt_states[i].numpy() if gt else None))
        if not predicted_contacts:  # contacts were given: no CP error to report
            rows[-1] = ClipMetrics(**{**rows[-1].__dict__, "cp_m": float("nan")})
    return rows


@torch.no_grad()
def evaluate_model(model, dataset, table, backbone, sim, camera, batch_size: int = 32,
                   init_noise: tuple[float, float] | None = None, seed: int = 0,
                   keep: dict | None = None) -> tuple[dict, int]:
    """(summary dict of :func:`learn.metrics.summarize`, number of dropped non-finite clips). ``keep``: a
    dict that receives the predictions (ids, forces (B, T-1, K, 3) N, contacts (B, K, 3) m, states (B, T, 13))."""
    model.eval()
    rows, dropped = [], 0
    rng = np.random.default_rng(seed)
    for batch in batches(dataset, batch_size):
        if init_noise is not None:
            batch = perturb_state0(batch, *init_noise, rng)
        pred = model(batch, batch_features(backbone, table, batch), sim)
        dropped += int((~pred.ok).sum())
        good = torch.nonzero(pred.ok).flatten()
        sub = batch.select(good)
        rows += _clip_rows(sub, sim.objects, camera, None if pred.states is None else pred.states[good],
                           pred.contacts_used[good], None if pred.forces is None else pred.forces[good],
                           pred.contacts is not None)
        if keep is not None:
            keep.setdefault("ids", []).extend(sub.ids)
            keep.setdefault("contacts", []).append(pred.contacts_used[good].numpy())
            if pred.forces is not None:
                keep.setdefault("forces", []).append(pred.forces[good].numpy())
                keep.setdefault("states", []).append(pred.states[good].numpy())
    if not rows:
        raise ForceoptError("evaluate: every clip went non-finite")
    return summarize(rows), dropped


@torch.no_grad()
def evaluate_baselines(dataset, sim, camera, train_contacts: dict, batch_size: int = 32) -> dict:
    """{baseline name: summary} for the dataset (pseudo_label only where the clips have pseudo-labels)."""
    out = {}
    rows = {k: [] for k in bl.BASELINES}
    for batch in batches(dataset, batch_size):
        objects = sim.objects
        runs = []
        f = bl.zero_force(batch)
        runs.append(("zero_force", batch, f, *sim.rollout(batch.object_index, batch.state0, f, batch.contacts)))
        runs.append(("static_hold", batch, *bl.static_hold(batch, objects, sim)))
        if bool(batch.has_pseudo.any()):
            b = batch.select(torch.nonzero(batch.has_pseudo).flatten())
            runs.append(("pseudo_label", b, b.pseudo_forces, *sim.rollout(b.object_index, b.state0, b.pseudo_forces,
                                                                         b.contacts)))
        for name, b, f, states, ok in runs:
            keep = torch.nonzero(ok).flatten()
            rows[name] += _clip_rows(b.select(keep), objects, camera, states[keep], b.contacts[keep], f[keep], False)
        mc = bl.mean_contacts(train_contacts, batch, objects)
        rows["mean_cp"] += _clip_rows(batch, objects, camera, None, mc, None, True)
    for k, v in rows.items():
        if v:
            out[k] = summarize(v)
    return out


def parse_init_noise(text: str) -> tuple[float, float]:
    """``DEG,M`` as two finite numbers >= 0 (a rotation in degrees, a translation in metres)."""
    try:
        deg, met = (float(x) for x in text.split(","))
    except ValueError:
        raise ForceoptError(f"--init-noise: expected DEG,M (e.g. 5,0.01), got {text!r}") from None
    if not (np.isfinite(deg) and np.isfinite(met) and deg >= 0 and met >= 0):
        raise ForceoptError(f"--init-noise: DEG and M must be finite and >= 0, got {text!r}")
    return deg, met


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m learn.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="a ckpt_*.pt file or a run directory (uses ckpt_best.pt)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--data", default=None, help="dataset root (default: the one the run was trained on)")
    p.add_argument("--init-noise", default=None, help="DEG,M: rotate/translate the initial state")
    p.add_argument("--seeds", type=int, default=5, help="with --init-noise: draws of the noise, >= 1")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: also one)")
    args = p.parse_args(argv)

    def body() -> int:
        if args.seeds < 1:  # checked first: no draw has no mean to report
            raise ForceoptError(f"--seeds: must be >= 1, got {args.seeds}")
        noise = parse_init_noise(args.init_noise) if args.init_noise else None
        from learn.train import load_for_evaluation

        ctx = load_for_evaluation(args.checkpoint, args.data, args.split)
        result = {"checkpoint": str(ctx.checkpoint), "split": args.split, "mode": ctx.config.mode}
        if noise is not None:
            deg, met = noise
            runs = [evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera,
                                   init_noise=(deg, met), seed=s)[0]["overall"] for s in range(args.seeds)]
            keys = [k for k in runs[0] if k != "n_clips"]
            result["init_noise"] = {"degrees": deg, "metres": met, "seeds": args.seeds,
                                    "mean": {k: float(np.mean([r[k] for r in runs])) for k in keys},
                                    "sd": {k: float(np.std([r[k] for r in runs])) for k in keys}}
        else:
            summary, dropped = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            result.update(model=summary, dropped_nonfinite=dropped)
            if not args.no_baselines:
                result["baselines"] = evaluate_baselines(ctx.dataset, ctx.sim, ctx.camera, ctx.train_contacts)
        print(json.dumps(result, sort_keys=True))
        return 0

    return run_guarded("learn.evaluate", body)


if __name__ == "__main__":
    sys.exit(main())
