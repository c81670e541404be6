"""Metrics of a model and of the baselines that learn nothing on a split (what :mod:`learn.evaluate` and
training report): per clip, per object and overall."""


from __future__ import annotations

import numpy as np
import torch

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
