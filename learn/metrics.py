"""Evaluation metrics exactly as the paper defines them (LEARN.md §3.2), per clip, then per object and
overall; plus, on synthetic data (which the paper could not do), force errors against the true forces.

Per clip (frames 1..T-1 are simulated; frame 0 is the given initial state):
    kp_px:          mean Euclidean px error at 1920×1080 over visible keypoints (forceopt.metrics.kp_error_px),
                    predictions clamped to ±5000 px per coordinate first, as the authors' metric does
                    (LEARN.md §3.2): one diverging clip would otherwise decide a mean over clips.
    cp_m:           mean over the 5 fingers of ‖ĉ − c‖, object frame, m (NaN when contacts are not predicted).
    rotation:       mean of 1 − ⟨q̂, q⟩² against the annotated poses.
    translation_m:  mean ‖p̂ − p‖ against the annotated poses, m.
    net_force_N:    mean over frames of ‖Σ_k F̂_k − Σ_k F_k‖ (ground truth only).
    net_torque_Nm:  mean over frames of ‖τ̂ − τ‖, τ = Σ_k (R c_k) × F_k about the COM at the frame's start
                    pose (each side with its own contacts and trajectory).
    finger_force_N: mean over frames and fingers of ‖F̂_k − F_k‖ (the unobservable split, DESIGN §7).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from forceopt.geometry.rotations import quat_distance, unitquat_to_rotmat
from forceopt.metrics import kp_error_px

NAN = float("nan")
KP_CLAMP_PX = 5000.0  # the authors' clamp on predicted pixels before the KP error (solvers/metrics.py)


@dataclass(frozen=True)
class ClipMetrics:
    """Metrics of one clip (module docstring)."""

    id: str
    object: str
    kp_px: float = NAN
    cp_m: float = NAN
    rotation: float = NAN
    translation_m: float = NAN
    net_force_N: float = NAN
    net_torque_Nm: float = NAN
    finger_force_N: float = NAN


def net_torque(forces, contacts, states):
    """(T-1, 3) N·m world: Σ_k (R_t c_k) × F_tk about the COM at each frame's start, from forces (T-1, K, 3)
    N world, contacts (K, 3) m object frame and states (T, 13) (the ``net_torque_Nm`` metric's)."""
    R = unitquat_to_rotmat(states[:-1, 3:7])  # (T-1, 3, 3) frame-start rotations
    lever = np.einsum("tij,kj->tki", R, contacts)
    return np.cross(lever, forces).sum(1)


def clip_metrics(clip_id: str, obj: str, sim_px=None, annotated_px=None, visible=None, states=None, poses=None,
                 contacts=None, gt_contacts=None, forces=None, gt_forces=None, gt_states=None) -> ClipMetrics:
    """Metrics of one clip from numpy arrays: sim_px/annotated_px (T, N, 2), visible (T, N), states (T, 13),
    poses (T, 7), contacts/gt_contacts (K, 3) m, forces/gt_forces (T-1, K, 3) N, gt_states (T, 13)."""
    m = {}
    if states is not None:
        m["kp_px"] = kp_error_px(np.clip(sim_px, -KP_CLAMP_PX, KP_CLAMP_PX), np.where(visible[..., None], annotated_px, np.nan), visible)
        m["rotation"] = float(quat_distance(states[1:, 3:7], poses[1:, 3:7]).mean())
        m["translation_m"] = float(np.linalg.norm(states[1:, :3] - poses[1:, :3], axis=-1).mean())
    if contacts is not None and gt_contacts is not None:
        m["cp_m"] = float(np.linalg.norm(contacts - gt_contacts, axis=-1).mean())
    if forces is not None and gt_forces is not None and states is not None:
        m["net_force_N"] = float(np.linalg.norm(forces.sum(1) - gt_forces.sum(1), axis=-1).mean())
        m["net_torque_Nm"] = float(np.linalg.norm(net_torque(forces, contacts, states)
                                                  - net_torque(gt_forces, gt_contacts, gt_states), axis=-1).mean())
        m["finger_force_N"] = float(np.linalg.norm(forces - gt_forces, axis=-1).mean())
    return ClipMetrics(clip_id, obj, **m)


def summarize(clips: list[ClipMetrics]) -> dict:
    """{"overall": {metric: mean}, "per_object": {name: {metric: mean}}, "n_clips": n}; NaN-valued
    metrics (not applicable) are left out; means skip NaN clips (e.g. no visible keypoint)."""
    keys = [k for k in asdict(clips[0]) if k not in ("id", "object")] if clips else []

    def agg(rows):
        out = {}
        for k in keys:
            vals = np.array([getattr(r, k) for r in rows], float)
            if np.isfinite(vals).any():
                out[k] = float(np.nanmean(vals))
        out["n_clips"] = len(rows)
        return out

    per = {o: agg([c for c in clips if c.object == o]) for o in sorted({c.object for c in clips})}
    return {"overall": agg(clips), "per_object": per, "n_clips": len(clips)}


def finite_or_none(x: float):
    """JSON has no NaN: None stands for not applicable."""
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x
