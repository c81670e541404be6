"""Small synthetic sequences with exact ground truth for the fit tests (and the benchmark's smoke run).

A box held by a thumb on one face and four fingers on the opposite one; the net wrench is gravity
compensation plus a smooth, seeded wobble; the finger forces are its minimum-norm friction-cone split
(the SOCP of :mod:`forceopt.wrench`), solved
frame by frame at the rotation each frame starts with); keypoints are the exact projections of the replica rollout (optionally noisy).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.geometry.projection import state_to_keypoints_px
from forceopt.geometry.rotations import random_unitquat, unitquat_to_rotmat
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import closest_surface_points
from forceopt.sim import SimConfig, make_simulator
from forceopt.wrench import distribute_wrench

EXTENTS = (0.2, 0.1, 0.06)  # m; distinct principal moments, axes = object axes


def box_object(mass: float = 0.5) -> RigidObject:
    return RigidObject.box("test_box", EXTENTS, mass)


def grasp_contacts(obj: RigidObject, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(5, 3) contacts on the box (thumb on −y, four fingers on +y) and their (5, 3) inward normals."""
    hy = EXTENTS[1] / 2
    xs = np.array([0.0, -0.06, -0.02, 0.02, 0.06]) * (1 + 0.1 * rng.uniform(-1, 1, 5))
    zs = rng.uniform(-0.015, 0.015, 5)
    ys = np.array([-hy, hy, hy, hy, hy])
    sp = closest_surface_points(obj, np.stack([xs, ys, zs], 1))
    return sp.points, sp.normals


def make_sequence(seed: int = 0, n_frames: int = 10, noise_px: float = 0.0, wobble: float = 0.3,
                  seq_id: str | None = None, invisible: np.ndarray | None = None) -> Sequence:
    """A Sequence with gt_states/gt_forces; ``noise_px`` Gaussian px noise per coordinate on the
    annotations (the clean keypoints are in ``meta["clean_keypoints_px"]``)."""
    rng = np.random.default_rng(seed)
    obj = box_object()
    config = SimConfig()
    model = make_simulator("casadi").frame_model(obj, config)
    contacts, normals = grasp_contacts(obj, rng)
    q0 = random_unitquat(1, rng)[0]
    state0 = np.concatenate([[rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.5, 0.7)],
                             q0, rng.normal(0, 0.05, 3), rng.normal(0, 0.2, 3)])
    g = np.asarray(config.gravity)
    T1 = n_frames - 1
    t = np.arange(T1)[:, None]
    phase = rng.uniform(0, 2 * np.pi, 6)
    wrench = np.zeros((T1, 6))
    wrench[:, :3] = -obj.mass * g + wobble * np.sin(0.4 * t + phase[:3])
    wrench[:, 3:] = 0.005 * wobble * np.sin(0.3 * t + phase[3:])
    states = np.empty((n_frames, 13))
    states[0] = state0
    forces = np.empty((T1, 5, 3))
    for k in range(T1):  # frame by frame: the split is solved at the rotation the frame starts with
        R = unitquat_to_rotmat(states[k, 3:7])
        sol = distribute_wrench(wrench[k:k + 1], (contacts @ R.T)[None], (normals @ R.T)[None], mu=0.8)
        forces[k] = sol.forces[0]
        states[k + 1] = model.step(states[k], forces[k], contacts)
    clean = state_to_keypoints_px(states, obj.keypoints, DATASETFORCE_CAMERA)
    kp = clean + noise_px * rng.normal(size=clean.shape)
    visible = np.ones((n_frames, 10), bool) if invisible is None else ~invisible
    kp = np.where(visible[..., None], kp, np.nan)
    frames = tuple(f"frame_{i:03d}" for i in range(n_frames))
    return Sequence(seq_id or f"test_box_{seed}", obj, DATASETFORCE_CAMERA, g, config.fps, frames, kp,
                    visible, state0, contacts, split="test", gt_states=states, gt_forces=forces,
                    meta={"clean_keypoints_px": clean, "wrench_status": sol.status})


def with_far_click(seq: Sequence, frame: int = 5, keep: int = 4, shift=(45.0, -30.0)):
    """``seq`` with frame ``frame`` cut to ``keep`` visible points, one of them clicked ``shift`` px off:
    too few points for the per-frame PnP test to judge it (4 points leave 2 residual degrees of freedom);
    only the fitted trajectory can. Returns it and the (frame, point) of the click."""
    vis = seq.visible.copy()
    idx = np.flatnonzero(vis[frame])
    vis[frame, idx[keep:]] = False
    kp = np.where(vis[..., None], seq.keypoints_px, np.nan)
    kp[frame, idx[0]] += shift
    return dataclasses.replace(seq, visible=vis, keypoints_px=kp), (frame, int(idx[0]))
