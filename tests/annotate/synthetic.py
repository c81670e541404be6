"""A synthetic clip for the annotation tools: a box in front of the DatasetForce camera, turning and
moving, with exact keypoint and fingertip pixels (noise added by the tests with seeded generators)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import sample_surface


def box_object() -> RigidObject:
    return RigidObject.box("test_box", (0.20, 0.10, 0.06), 0.5)


def clip_poses(n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """(T, 7) [p, q XYZW]: the box ~0.6 m in front of the camera, rotating by up to ~40° over the clip."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    base = Rotation.from_rotvec(rng.normal(scale=0.5, size=3))
    t = np.linspace(0.0, 1.0, n_frames)
    rots = Rotation.from_rotvec(0.7 * t[:, None] * axis) * base
    p = np.stack([0.05 * np.sin(2 * t), -0.03 + 0.04 * t, 0.6 + 0.05 * t], axis=1)
    return np.concatenate([p, rots.as_quat()], axis=1)


def true_contacts(obj: RigidObject, rng: np.random.Generator) -> np.ndarray:
    """(5, 3) object frame: random points on the box surface."""
    return sample_surface(obj, 5, rng).points


def project_object_points(poses: np.ndarray, points_obj: np.ndarray) -> np.ndarray:
    """(T, N, 2) exact pixels of object points (N, 3) under poses (T, 7)."""
    R = Rotation.from_quat(poses[:, 3:]).as_matrix()
    xw = np.einsum("tij,nj->tni", R, points_obj) + poses[:, None, :3]
    return DATASETFORCE_CAMERA.project(xw)
