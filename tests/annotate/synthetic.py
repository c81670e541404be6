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


def write_box_dataset(root, seed: int = 0, n_frames: int = 16, noise_px: float = 0.0,
                      fingertips: bool = True) -> dict:
    """A DatasetForce dataset with the box: one train and one test recording of ``n_frames`` frames,
    exact (or ``noise_px``-noisy) keypoint and (unless not ``fingertips``) fingertip pixels, the true poses as the annotated poses
    and as ground truth. Returns {(split, clip_ind): (poses (N, 7), contacts (5, 3))}."""
    import datetime as dt

    from forceopt.data.datasetforce import DatasetConfig, image_path, timestamps_at_fps, write_dataset
    from forceopt.data.recording import Recording

    rng = np.random.default_rng(seed)
    obj = box_object()
    recs, truth = [], {}
    for clip, split in enumerate(("train", "test")):
        poses = clip_poses(n_frames, rng)
        contacts = true_contacts(obj, rng)
        kp = project_object_points(poses, obj.keypoints) + noise_px * rng.normal(size=(n_frames, 10, 2))
        tips = project_object_points(poses, contacts) + noise_px * rng.normal(size=(n_frames, 5, 2))
        visible = rng.random((n_frames, 10)) > 0.1
        kp[~visible] = np.nan
        tips[rng.random((n_frames, 5)) < 0.2] = np.nan
        times = timestamps_at_fps(dt.datetime(2020, 1, 1, 10, clip), n_frames, 30)
        states = np.concatenate([poses, np.zeros((n_frames, 6))], axis=1)
        recs.append(Recording(obj.name, clip, split, 30, times, tuple(image_path(obj.name, clip, t) for t in times),
                              kp, visible, poses, contacts, gt_states=states,
                              fingertips_px=tips if fingertips else None))
        truth[(split, clip)] = (poses, contacts)
    write_dataset(root, recs, objects={obj.name: obj}, config=DatasetConfig())
    return truth
