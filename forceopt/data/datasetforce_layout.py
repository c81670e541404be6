"""The DatasetForce on-disk layout (DESIGN.md §6): file names, time strings, and the pose conventions.

Layout under a dataset root (``{FPS}`` is the video rate, e.g. 30)::

    annotations/{split}_time_to_clip_ind.json     {object: {time: {"clip_ind": int, "image_adr": str}}}
    annotations/{split}_cleaned_start_states.json {"timestamps": [time, ...]}    allowed clip starts
    annotations/time_to_obj_state_fps_{FPS}.json  {object: {time: {"position": [3], "rotation": [4]}}}
    annotations/time_to_keypoint_fps_{FPS}.json   {object: {time: {"0".."9": {"x", "y", "label"}}}}
    annotations/time_to_fingertip_fps_{FPS}.json  same layout, keys "0".."4" (thumb..pinky); forceopt
                                                  extension, optional
    annotations/clean_clip_to_contact_point.json  {object: {clip_ind: {"contact_point": [[x, y, z] x 5]}}}
    images/<OBJECT>/image_*.jpeg
    objects_16k/<OBJECT>/google_16k/textured.obj, textured.urdf, <OBJECT>_keypoints.json ({"0".."9": [3]})
    synthetic/config.json       forceopt extension: camera, gravity, sim and generator config
    synthetic/ground_truth.npz  forceopt extension: "<object>/<clip_ind>/states" (N, 13) and
                                "<object>/<clip_ind>/forces" (N-1, 5, 3) per recording, SI, world frame

Conventions of the files (converted only here, at the boundary):
    * times are ``str(datetime)`` strings, ``YYYY-MM-DD HH:MM:SS.ffffff``;
    * positions are of the *mesh* origin (not the COM), metres, camera (= world) frame;
    * rotations are unit quaternions **w first** (w, x, y, z), mesh frame -> camera frame;
    * contact points and object keypoints are in mesh coordinates, metres;
    * keypoint pixels are at 1920x1080; ``label <= 2`` is a usable annotation, larger labels are not.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.errors import ForceoptError

ANNOTATIONS = "annotations"
USABLE_MAX_LABEL = 2
LABEL_VISIBLE = 2    # what the writer stores for a visible point (COCO's "labelled and visible")
LABEL_INVISIBLE = 3  # what the writer stores for a point it has no usable annotation for
SYNTHETIC_CONFIG = Path("synthetic") / "config.json"
GROUND_TRUTH = Path("synthetic") / "ground_truth.npz"


def clip_index_file(split: str) -> Path:
    return Path(ANNOTATIONS) / f"{split}_time_to_clip_ind.json"


def start_states_file(split: str) -> Path:
    return Path(ANNOTATIONS) / f"{split}_cleaned_start_states.json"


def obj_state_file(fps: int) -> Path:
    return Path(ANNOTATIONS) / f"time_to_obj_state_fps_{fps}.json"


def keypoint_file(fps: int) -> Path:
    return Path(ANNOTATIONS) / f"time_to_keypoint_fps_{fps}.json"


def fingertip_file(fps: int) -> Path:
    return Path(ANNOTATIONS) / f"time_to_fingertip_fps_{fps}.json"


def contact_point_file() -> Path:
    return Path(ANNOTATIONS) / "clean_clip_to_contact_point.json"


def object_dir(name: str) -> Path:
    return Path("objects_16k") / name / "google_16k"


def object_keypoints_file(name: str) -> Path:
    return object_dir(name) / f"{name}_keypoints.json"


def gt_key(object_name: str, clip_ind: int, what: str) -> str:
    """Member name in ``synthetic/ground_truth.npz``; ``what`` is "states" or "forces"."""
    return f"{object_name}/{clip_ind}/{what}"


# ---------------------------------------------------------------------------------------------- times
def format_time(t: _dt.datetime) -> str:
    """``str(datetime)`` with the microseconds always present (``str`` drops ``.000000``, which the
    authors' ``strptime('%Y-%m-%d %H:%M:%S.%f')`` would reject)."""
    return t.isoformat(sep=" ", timespec="microseconds")


def parse_time(s: str, where: str) -> _dt.datetime:
    """Parse a DatasetForce time string; ``where`` names the file for the error message."""
    try:
        return _dt.datetime.fromisoformat(s)
    except (TypeError, ValueError):
        raise ForceoptError(f"{where}: not a datetime string: {s!r}") from None


def timestamps_at_fps(start: _dt.datetime, n: int, fps: int) -> tuple[str, ...]:
    """n time strings from ``start`` at ``fps`` (frame i at round(i·10⁶/fps) µs), for writers of new
    recordings (the synthetic generator)."""
    return tuple(format_time(start + _dt.timedelta(microseconds=round(i * 1e6 / fps))) for i in range(n))


def image_path(object_name: str, clip_ind: int, timestamp: str) -> str:
    """Conventional image path (relative to the root) of one frame, named like the authors' files:
    ``images/<OBJECT>/image_<clip>_<Y>_<m>_<d>_<H>_<M>_<S>_<f>.jpeg``."""
    t = _dt.datetime.fromisoformat(timestamp)
    return f"images/{object_name}/image_{clip_ind}_{t.strftime('%Y_%m_%d_%H_%M_%S_%f')}.jpeg"


# ---------------------------------------------------------------------------------------------- poses
def com_poses_to_mesh_poses(poses: np.ndarray, com_in_mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Our poses -> the file's.

    Args:
        poses: (N, 7) [p(3) COM, q(4) xyzw], world frame.
        com_in_mesh: (3,) the COM in mesh coordinates (``RigidObject.com_in_mesh``).
    Returns:
        positions (N, 3) of the mesh origin, m, and rotations (N, 4) **wxyz**.
    """
    rot = Rotation.from_quat(poses[:, 3:7])
    # x_world = R x_obj + p_com and x_obj = x_mesh - com  =>  mesh origin at p_com - R com.
    positions = poses[:, :3] - rot.apply(com_in_mesh)
    return positions, np.roll(poses[:, 3:7], 1, axis=1)


def mesh_poses_to_com_poses(positions: np.ndarray, rotations_wxyz: np.ndarray,
                            com_in_mesh: np.ndarray) -> np.ndarray:
    """The file's poses -> ours: (N, 3) mesh-origin positions and (N, 4) wxyz rotations to (N, 7)
    [p COM, q xyzw]. Rotations are normalised (annotations are rounded)."""
    q = np.roll(np.asarray(rotations_wxyz, float), -1, axis=1)
    norms = np.linalg.norm(q, axis=1, keepdims=True)
    if (norms < 1e-9).any():
        raise ForceoptError("object pose rotation: zero quaternion")
    q = q / norms
    p = np.asarray(positions, float) + Rotation.from_quat(q).apply(com_in_mesh)
    return np.concatenate([p, q], axis=1)
