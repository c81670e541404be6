"""Loss terms (LEARN.md §2), per sample, so that dropped (non-finite) clips leave the mean.

Shapes: states (B, T, 13) simulated, row 0 the initial state; keypoints px (B, T, N, 2) at 1920×1080
with 0 where invisible and ``visible`` (B, T, N); only frames 1..T-1 count (frame 0 is given).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn import functional as F

from forceopt.geometry.camera import Camera
from forceopt.geometry.rotations import unitquat_to_rotmat
from learn.config import LossConfig
from learn.data import ClipBatch, ObjectTable

IMAGE_WH = (1920.0, 1080.0)


def project_keypoints(states: torch.Tensor, keypoints_obj: torch.Tensor, camera: Camera) -> torch.Tensor:
    """(B, T, 13) states and per-sample keypoints (B, N, 3) m object frame -> (B, T, N, 2) px."""
    R = unitquat_to_rotmat(states[..., 3:7])  # (B, T, 3, 3)
    world = torch.einsum("btij,bnj->btni", R, keypoints_obj) + states[..., None, :3]
    # Points at or behind the camera cannot occur for a held object; clamp so no inf reaches autograd.
    world = torch.cat([world[..., :2], world[..., 2:].clamp_min(1e-3)], -1)
    return camera.project(world)


def kp_loss(px: torch.Tensor, target: torch.Tensor, visible: torch.Tensor, kind: str) -> torch.Tensor:
    """(B,) L_keypoint over frames 1..T-1.

    ``squared`` (the paper's ‖l − π‖²): mean over visible keypoints of ‖(π − l)/1920‖².
    ``smoothl1`` (the authors'): SmoothL1 (β = 1) on px / (1920, 1080) per axis, prediction clamped to
    ±5, summed over visible coordinates / all coordinates.
    ``distance``: mean over visible keypoints of ‖π − l‖ / 1920 (the KP metric's own average).
    """
    px, target, vis = px[:, 1:], target[:, 1:], visible[:, 1:]
    if kind in ("squared", "distance"):
        err = (((px - target) / IMAGE_WH[0]) ** 2).sum(-1)  # squared distance
        if kind == "distance":  # √ with a floor of 1e-3 px, so its gradient stays finite at a perfect fit
            err = (err + (1e-3 / IMAGE_WH[0]) ** 2).sqrt()
        return (err * vis).flatten(1).sum(-1) / vis.flatten(1).sum(-1).clamp_min(1)
    wh = torch.tensor(IMAGE_WH, dtype=px.dtype)
    pred = (px / wh).clamp(-5, 5)
    per = F.smooth_l1_loss(pred, target / wh, reduction="none", beta=1.0)
    return (per * vis[..., None]).flatten(1).sum(-1) / (vis[0].numel() * 2)


def cp_loss(pred: torch.Tensor, target: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """(B,) L_cp = mean over fingers of ‖ĉ − c‖² / r² (contacts (B, K, 3) m, radius (B,) m)."""
    return (((pred - target) / radius[:, None, None]) ** 2).sum(-1).mean(-1)


def force_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """(B,) L_force = mean over frames and fingers of ‖F − F_pseudo‖² / (m·|g|)² ((B, T-1, K, 3) N)."""
    return (((pred - target) / weight[:, None, None, None]) ** 2).sum(-1).flatten(1).mean(-1)


def wrench_loss(pred: torch.Tensor, target: torch.Tensor, lever_arms: torch.Tensor, weight: torch.Tensor,
                radius: torch.Tensor) -> torch.Tensor:
    """(B,) mean over frames of the net wrench's ‖ΔF‖²/(m·|g|)² + ‖Δτ‖²/(m·|g|·r)² between forces ``pred``
    and ``target`` (B, T-1, K, 3) N world at ``lever_arms`` (B, T-1, K, 3) m world; weight, radius (B,)."""
    d = pred - target
    f = d.sum(-2) / weight[:, None, None]
    tau = torch.linalg.cross(lever_arms, d).sum(-2) / (weight * radius)[:, None, None]
    return ((f * f).sum(-1) + (tau * tau).sum(-1)).mean(-1)


def torque_prior(wrenches: torch.Tensor, objects: ObjectTable, batch: ClipBatch, gravity: float) -> torch.Tensor:
    """(B,) mean over frames of ‖τ‖² / (m·|g|·r)² of the net wrenches (B, T-1, 6) [F N; τ N·m] the
    ``wrench`` head asked for: the static hold's torque is 0, so this is its residual's."""
    scale = objects.mass[batch.object_index] * gravity * objects.radius[batch.object_index]
    tau = wrenches[..., 3:] / scale[:, None, None]
    return (tau * tau).sum(-1).mean(-1)


def wrench_smoothness(wrenches: torch.Tensor, objects: ObjectTable, batch: ClipBatch, gravity: float) -> torch.Tensor:
    """(B,) mean over consecutive frames of ‖ΔF‖² / (m·|g|)² + ‖Δτ‖² / (m·|g|·r)², Δ the change of the
    net wrench (B, T-1, 6) the ``wrench`` head asked for from one frame to the next: a hand's forces
    change smoothly, and a force that flips from frame to frame barely moves the keypoints (the motion
    integrates it twice), so L_kp alone leaves that noise in (0 for a clip of one transition)."""
    m = objects.mass[batch.object_index] * gravity
    scale = torch.stack([m, m, m, *(3 * [m * objects.radius[batch.object_index]])], -1)  # (B, 6)
    d = (wrenches[:, 1:] - wrenches[:, :-1]) / scale[:, None, :]
    if d.shape[1] == 0:
        return torch.zeros(wrenches.shape[0], dtype=wrenches.dtype)
    return (d * d).sum(-1).mean(-1)


def frame_lever_arms(batch: ClipBatch) -> torch.Tensor:
    """(B, T-1, K, 3) m world: the contacts' lever arms at each frame a transition starts from
    (:meth:`ClipBatch.frame_start_states`)."""
    R = unitquat_to_rotmat(batch.frame_start_states()[..., 3:7])
    return torch.einsum("btij,bkj->btki", R, batch.contacts)


@dataclass(frozen=True)
class LossTerms:
    """The batch loss and its parts (means over the clips that count).

    total: scalar tensor to back-propagate; kp, cp, force: floats (NaN when unused);
    n_used: clips in the mean; n_dropped: clips dropped for non-finite simulation.
    """

    total: torch.Tensor
    kp: float
    cp: float
    force: float
    n_used: int
    n_dropped: int


def _masked_mean(x: torch.Tensor, mask: torch.Tensor, count: torch.Tensor | None = None) -> torch.Tensor:
    x = torch.where(mask, x, torch.zeros_like(x))
    return x.sum() / (mask.sum() if count is None else count).clamp_min(1)


def counted(pred, batch: ClipBatch, mode: str) -> torch.Tensor:
    """(B,) bool: the clips a mode's loss averages over (finite simulation; regress: and a pseudo-label)."""
    return pred.ok & batch.has_pseudo if mode == "regress" else pred.ok


def compute_loss(pred, batch: ClipBatch, objects: ObjectTable, camera: Camera, mode: str,
                 config: LossConfig, gravity: float = 9.81, count: torch.Tensor | None = None) -> LossTerms:
    """The mode's training loss for a batch's :class:`learn.model.Prediction`.

    joint: L_kp + w·L_cp; separate: the same (the decoder saw the true contacts); gt-cp, init-pose: L_kp;
    each with ``torque_prior`` · :func:`torque_prior` and ``wrench_smooth`` · :func:`wrench_smoothness`
    added when set and the head is ``wrench``;
    cp-only: L_cp; regress: L_force on the clips with pseudo-labels. ``gravity``: |g|, m/s².
    ``count``: the divisor of each mean instead of the number of :func:`counted` clips; data-parallel
    training passes that number over the combined batch, so a rank's terms are its share of the mean
    over the combined batch (summed over the ranks, they are that mean).
    """
    ok = counted(pred, batch, mode)
    total = torch.zeros((), dtype=torch.float64)
    kp = cp = fl = float("nan")
    r = objects.radius[batch.object_index]
    if mode in ("joint", "separate", "gt-cp", "init-pose"):
        px = project_keypoints(pred.states, objects.keypoints[batch.object_index], camera)
        lk = _masked_mean(kp_loss(px, batch.keypoints_px, batch.visible, config.kp), ok, count)
        total = total + lk
        kp = float(lk.detach())
        if config.torque_prior > 0 and pred.wrenches is not None:
            total = total + config.torque_prior * _masked_mean(torque_prior(pred.wrenches, objects, batch, gravity),
                                                               ok, count)
        if config.wrench_smooth > 0 and pred.wrenches is not None:
            total = total + config.wrench_smooth * _masked_mean(
                wrench_smoothness(pred.wrenches, objects, batch, gravity), ok, count)
    if mode in ("joint", "separate", "cp-only"):
        lc = _masked_mean(cp_loss(pred.contacts, batch.contacts, r), ok, count)
        total = total + (config.cp_weight if mode != "cp-only" else 1.0) * lc
        cp = float(lc.detach())
    if mode == "regress":
        weight = objects.mass[batch.object_index] * gravity
        if config.force == "finger":
            per = force_loss(pred.forces, batch.pseudo_forces, weight)
        else:
            per = wrench_loss(pred.forces, batch.pseudo_forces, frame_lever_arms(batch), weight, r)
        lf = _masked_mean(per, ok, count)
        total = total + lf
        fl = float(lf.detach())
    return LossTerms(total, kp, cp, fl, int(ok.sum()), int((~pred.ok).sum()))
