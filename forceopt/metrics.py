"""Metrics of a fitted (or predicted) interaction, as the fit reports them.

Conventions: T video frames, frames 1..T−1 are *simulated* (frame 0 is the given initial state);
forces (T−1, K, 3) world frame N; states (T, 13); keypoints px at 1920×1080. Every "relative" error
is a ratio of Frobenius norms over all frames: ``‖x − x_gt‖ / ‖x_gt‖`` (NaN when ‖x_gt‖ = 0).

- ``kp_error_px``: mean Euclidean distance (px) between simulated and annotated keypoints over the
  visible keypoints of the simulated frames (the paper's KP error).
- ``net_force_rel_error``: relative error of the per-frame net force Σ_k F_tk.
- ``net_torque_rel_error``: relative error of the per-frame net torque about the COM averaged over the
  frame's substeps (:func:`net_torque`; the frame-start torque for body-frame forces), each side with
  its own contacts and (substep) trajectory.
  A held object's net torque is often tiny (it barely turns), so this ratio can be large while the
  torque error is far below what the keypoints resolve; ``net_torque_rms_error_Nm`` (RMS over frames
  of the torque error's norm) gives the absolute size.
- ``contact_force_rel_error``: relative error of the per-finger forces (the unobservable split:
  DESIGN.md §7; it measures the prior as much as the fit).
- ``rotation_error``: mean over simulated frames of the paper's 1 − ⟨q, q_gt⟩² (sign-invariant).
- ``translation_error_m``: mean over simulated frames of ‖p − p_gt‖, m.
- ``cone_violation_N``: max over fingers and frames of how far a force lies outside its friction cone
  (max(0, ‖f_t‖ − μ n·f)), normals at the frame's rotation, N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.geometry.rotations import quat_distance, unitquat_to_rotmat
from forceopt.wrench import friction_cone_margin


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    d = float(np.linalg.norm(ref))
    return float(np.linalg.norm(x - ref) / d) if d > 0 else float("nan")


def kp_error_px(sim_px: np.ndarray, annotated_px: np.ndarray, visible: np.ndarray) -> float:
    """Mean px distance over visible keypoints of frames 1..T−1; (T, N, 2), (T, N, 2), (T, N) bool."""
    vis = np.asarray(visible, bool).copy()
    vis[0] = False
    if not vis.any():
        return float("nan")
    return float(np.linalg.norm(sim_px[vis] - annotated_px[vis], axis=-1).mean())


def per_frame_kp_error_px(sim_px: np.ndarray, annotated_px: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """(T,) mean px error over each frame's visible keypoints (NaN where none is visible)."""
    err = np.where(visible, np.linalg.norm(sim_px - annotated_px, axis=-1), np.nan)
    out = np.full(err.shape[0], np.nan)
    has = visible.any(1)
    out[has] = np.nanmean(err[has], axis=1)
    return out


def net_torque(forces: np.ndarray, contacts: np.ndarray, substep_quats: np.ndarray) -> np.ndarray:
    """(T−1, 3) net torque about the COM each frame's forces exert, N·m, *averaged over the frame's
    substeps*: mean_k Σ_i (R_{t,k} c_i) × F_ti, R_{t,k} the rotation at the start of substep k.

    Why an average: with world-frame forces held over the frame (``SimConfig.force_frame="world"``)
    the lever arms turn with the object during the frame, so the internal (squeeze) forces —
    unobservable, set by the prior — add a torque of order |F|·|c|·ω·Δt (as large as the whole net
    torque of a gently held object). The motion then pins neither the frame-start torque nor this
    average exactly (it depends on the split through that squeeze term); the average is the torque
    the integrator actually applied, so fitted and true forces are compared on the same footing.
    With ``force_frame="body"`` (the synthetic generator's default) the forces turn with the body,
    the squeeze is an exact null space and the frame-start torque is exactly what the motion
    determines: pass the frame-start rotations, ``substep_quats = states[:-1, None, 3:7]`` (n = 1).

    Args:
        forces: (T−1, K, 3) world frame, N; contacts: (K, 3) object frame, m;
        substep_quats: (T−1, n, 4) XYZW rotation at the start of every substep of every frame (from a
            rollout of the trajectory these forces drive).
    """
    R = unitquat_to_rotmat(np.asarray(substep_quats, float))  # (T−1, n, 3, 3)
    lever = np.einsum("tsij,kj->tski", R, contacts).mean(1)  # (T−1, K, 3)
    return np.cross(lever, forces).sum(1)


def cone_violation(forces: np.ndarray, normals_obj: np.ndarray, quats: np.ndarray, mu: float) -> float:
    """Max distance (N) outside the friction cone over fingers and frames (0 when every force is in)."""
    normals = np.einsum("tij,kj->tki", unitquat_to_rotmat(quats), normals_obj)
    return float(max(0.0, -friction_cone_margin(forces, normals, mu).min()))


@dataclass(frozen=True)
class GroundTruthMetrics:
    """Errors against ground truth (definitions in the module docstring)."""

    net_force_rel_error: float
    net_torque_rel_error: float
    net_torque_rms_error_Nm: float
    contact_force_rel_error: float
    rotation_error: float
    translation_error_m: float


def ground_truth_metrics(forces: np.ndarray, contacts: np.ndarray, states: np.ndarray,
                         gt_forces: np.ndarray, gt_contacts: np.ndarray, gt_states: np.ndarray,
                         substep_quats: np.ndarray, gt_substep_quats: np.ndarray) -> GroundTruthMetrics:
    """Fitted forces (T−1, K, 3), contacts (K, 3), simulated states (T, 13) and their substep
    rotations (T−1, n, 4) against the truth (same shapes)."""
    tau = net_torque(forces, contacts, substep_quats)
    tau_gt = net_torque(gt_forces, gt_contacts, gt_substep_quats)
    return GroundTruthMetrics(
        net_force_rel_error=_rel(forces.sum(1), gt_forces.sum(1)),
        net_torque_rel_error=_rel(tau, tau_gt),
        net_torque_rms_error_Nm=float(np.sqrt(((tau - tau_gt) ** 2).sum(-1).mean())),
        contact_force_rel_error=_rel(forces, gt_forces),
        rotation_error=float(quat_distance(states[1:, 3:7], gt_states[1:, 3:7]).mean()),
        translation_error_m=float(np.linalg.norm(states[1:, :3] - gt_states[1:, :3], axis=-1).mean()),
    )
