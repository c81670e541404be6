"""Seeded builders of Recordings and objects for the dataset tests (random data, not physics)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import trimesh

from forceopt.data.datasetforce_layout import image_path, timestamps_at_fps
from forceopt.data.recording import Recording
from forceopt.geometry.rotations import random_unitquat
from forceopt.objects.rigid import RigidObject


def offset_box(name: str = "offset_box") -> RigidObject:
    """A box whose mesh origin is not its COM (com_in_mesh = [0.03, -0.02, 0.05]), so every mesh/COM
    conversion of the reader and writer is exercised."""
    mesh = trimesh.creation.box(extents=[0.08, 0.12, 0.2])
    mesh.apply_translation([0.03, -0.02, 0.05])
    return RigidObject.from_mesh(name, mesh, 0.4)


def make_recording(gen: np.random.Generator, object_name: str, clip_ind: int, split: str, n: int,
                   start: dt.datetime, fps: int = 30, ground_truth: bool = True,
                   fingertips: bool = False) -> Recording:
    """A recording of n frames with random poses in front of the camera, random pixels with ~20%
    invisible (NaN), random contacts; optional random ground truth and fingertips."""
    ts = timestamps_at_fps(start, n, fps)
    kp = gen.uniform(0.0, 1900.0, (n, 10, 2))
    vis = gen.random((n, 10)) > 0.2
    kp[~vis] = np.nan
    poses = np.concatenate([gen.normal([0.0, 0.0, 0.8], 0.1, (n, 3)), random_unitquat(n, gen)], axis=1)
    tips = None
    if fingertips:
        tips = gen.uniform(0.0, 1900.0, (n, 5, 2))
        tips[gen.random((n, 5)) < 0.3] = np.nan
    return Recording(
        object_name, clip_ind, split, fps, ts, tuple(image_path(object_name, clip_ind, t) for t in ts),
        kp, vis, poses, gen.normal(0.0, 0.03, (5, 3)),
        gt_states=gen.normal(size=(n, 13)) if ground_truth else None,
        gt_forces=gen.normal(size=(n - 1, 5, 3)) if ground_truth else None,
        fingertips_px=tips,
    )


def small_dataset(gen: np.random.Generator) -> tuple[list[Recording], dict[str, RigidObject]]:
    """Two objects, four recordings over the three splits: lengths 12, 15, 9 (< 10: no clip) and 11."""
    a, b = offset_box("box_a"), offset_box("box_b").with_mass(0.7)
    t0 = dt.datetime(2019, 6, 1, 12, 0, 0)
    recs = [
        make_recording(gen, "box_a", 0, "train", 12, t0, fingertips=True),
        make_recording(gen, "box_a", 1, "val", 15, t0 + dt.timedelta(minutes=1)),
        make_recording(gen, "box_b", 2, "train", 9, t0 + dt.timedelta(minutes=2), ground_truth=False),
        make_recording(gen, "box_b", 3, "test", 11, t0 + dt.timedelta(minutes=3)),
    ]
    return recs, {"box_a": a, "box_b": b}


def frames_for(gen: np.random.Generator, recs: list[Recording], size: int = 16) -> dict:
    """Random (N, size, size, 3) uint8 frames per recording, keyed (object_name, clip_ind)."""
    return {(r.object_name, r.clip_ind): gen.integers(0, 256, (r.n_frames, size, size, 3), dtype=np.uint8)
            for r in recs}
