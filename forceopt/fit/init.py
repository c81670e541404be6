"""Initial forces from the keypoints alone: poses → implied net wrench → friction-cone split.

1. **Poses.** Frame 0 is the sequence's initial state. Every later frame is solved by robust PnP
   (:func:`forceopt.geometry.projection.keypoints_px_to_pose`) warm-started from the previous frame's
   pose; a frame whose keypoints do not suffice (< 3 visible) or whose PnP fails keeps the previous
   pose (so its implied acceleration is that of a pause; the optimiser corrects it).
2. **Net wrench.** The integrator holds a frame's force over its n substeps of dt, so exactly
   ``p_{t+1} = p_t + n·dt·v_t + n(n+1)/2·dt²·a_t`` and ``v_{t+1} = v_t + n·dt·a_t``; starting from
   the known v0 this recursion gives a_t (exact on noise-free data). The same with the rotation
   vector of ``q_{t+1} q_t⁻¹`` and ω gives the angular acceleration α_t (first order in the
   rotation per frame). Newton–Euler: ``F_t = m(a_t − g)``, ``τ_t = I_w α_t + ω_t × I_w ω_t``,
   ``I_w = R_t I R_tᵀ``.
3. **Split.** The wrench of every frame is distributed over the contacts by the minimum-norm
   friction-cone SOCP (:func:`forceopt.wrench.distribute_wrench`, CLARABEL), contacts and normals
   rotated by R_t.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError
from forceopt.geometry.projection import keypoints_px_to_pose
from forceopt.sim.base import SimConfig
from forceopt.wrench import distribute_wrench

MIN_PNP_KEYPOINTS = 3  # with a warm start (the previous frame's pose)


@dataclass(frozen=True)
class Initialisation:
    """What the keypoints alone imply.

    Attributes:
        poses: (T, 7) [p (m), q xyzw] per frame, world frame (row 0: the initial state's pose).
        pose_solved: (T,) bool, PnP solved the frame (row 0: True).
        pnp_rms_px: (T,) PnP RMS reprojection error, px (NaN where unsolved; 0 for frame 0).
        wrench: (T−1, 6) implied net wrench [F (N); τ about the COM (N·m)], world frame.
        forces: (T−1, K, 3) its friction-cone split, world frame, N.
        static_forces: (T−1, K, 3) the split of the static wrench (−m g, no torque): the fallback
            start when noisy poses make the implied wrench useless (the fit keeps whichever of the two
            reproduces the keypoints better when simulated).
        wrench_status: the SOCP's status ("optimal" or "soft": not every wrench reproducible).
        seconds: wall time, s.
    """

    poses: np.ndarray
    pose_solved: np.ndarray
    pnp_rms_px: np.ndarray
    wrench: np.ndarray
    forces: np.ndarray
    static_forces: np.ndarray
    wrench_status: str
    seconds: float


def track_poses(seq: Sequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, 7) poses, (T,) solved flags, (T,) PnP RMS px (see the module docstring, step 1)."""
    T = seq.n_frames
    poses = np.empty((T, 7))
    poses[0] = seq.state0[:7]
    solved = np.zeros(T, bool)
    solved[0] = True
    rms = np.full(T, np.nan)
    rms[0] = 0.0
    for t in range(1, T):
        poses[t] = poses[t - 1]
        if seq.visible[t].sum() < MIN_PNP_KEYPOINTS:
            continue
        try:
            res = keypoints_px_to_pose(seq.keypoints_px[t], seq.visible[t], seq.object.keypoints, seq.camera,
                                       init=(poses[t - 1, :3], poses[t - 1, 3:7]))
        except ForceoptError:
            continue
        q = res.q if np.dot(res.q, poses[t - 1, 3:7]) >= 0 else -res.q  # keep quaternions continuous
        poses[t] = np.concatenate([res.p, q])
        solved[t] = True
        rms[t] = res.rms_px
    return poses, solved, rms


def implied_wrench(seq: Sequence, poses: np.ndarray, config: SimConfig) -> np.ndarray:
    """(T−1, 6) net wrench [F; τ] (N, N·m, world frame) that moves the object through ``poses``
    (T, 7) from the initial velocity (see the module docstring, step 2)."""
    n, dt = config.substeps, config.dt
    span, area = n * dt, n * (n + 1) / 2 * dt * dt
    g = np.asarray(config.effective_gravity(), float)
    obj = seq.object
    v, w = seq.state0[7:10].copy(), seq.state0[10:13].copy()
    T1 = poses.shape[0] - 1
    wrench = np.empty((T1, 6))
    rots = Rotation.from_quat(poses[:, 3:7])
    for t in range(T1):
        a = (poses[t + 1, :3] - poses[t, :3] - span * v) / area
        phi = (rots[t + 1] * rots[t].inv()).as_rotvec()
        alpha = (phi - span * w) / area
        R = rots[t].as_matrix()
        I_w = R @ obj.inertia @ R.T
        wrench[t, :3] = obj.mass * (a - g)
        wrench[t, 3:] = I_w @ alpha + np.cross(w, I_w @ w)
        v, w = v + span * a, w + span * alpha
    return wrench


def initialise(seq: Sequence, normals_obj: np.ndarray, mu: float, config: SimConfig) -> Initialisation:
    """Initial forces of ``seq`` (module docstring); ``normals_obj`` (K, 3) inward unit normals at the
    contacts, object frame."""
    t0 = time.perf_counter()
    poses, solved, rms = track_poses(seq)
    wrench = implied_wrench(seq, poses, config)
    R = Rotation.from_quat(poses[:-1, 3:7]).as_matrix()  # (T−1, 3, 3) at each frame's start
    lever = np.einsum("tij,kj->tki", R, seq.contacts)
    normals = np.einsum("tij,kj->tki", R, normals_obj)
    sol = distribute_wrench(wrench, lever, normals, mu=max(mu, 1e-6))
    static = np.zeros_like(wrench)
    static[:, :3] = -seq.object.mass * np.asarray(config.effective_gravity(), float)
    static_sol = distribute_wrench(static, lever, normals, mu=max(mu, 1e-6))
    return Initialisation(poses, solved, rms, wrench, sol.forces, static_sol.forces, sol.status,
                          time.perf_counter() - t0)
