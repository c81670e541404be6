"""Per-frame 6D object poses from 2D keypoint annotations (PnP), the paper's pose annotation.

Each frame is solved on its own by :func:`forceopt.geometry.projection.keypoints_px_to_pose` (robust
PnP with the camera's distortion, its own DLT / multi-start initialisation). Frames are deliberately
*not* chained (previous pose as the start): measured on the demo data, a chained track that once lands
on the mirror branch of a thin object (the hammer) stays there for many frames (median rotation error
0.82 against 4e-4 independently), while starting from the previous pose never gave a better fit.
A frame with fewer than ``min_visible`` visible keypoints, or whose PnP fails, is left unsolved (NaN
pose, ``solved = False``): with fewer than 4 points a pose is ambiguous.

Shapes: keypoints_px (T, 10, 2) px at the camera's resolution (NaN where invisible), visible (T, 10)
bool; poses (T, 7) ``[p(3) COM, q(4) XYZW]`` world (= camera) frame, m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError, check_shape
from forceopt.geometry.camera import Camera
from forceopt.geometry.projection import keypoints_px_to_pose
from forceopt.geometry.rotations import quat_distance
from forceopt.objects.rigid import N_KEYPOINTS


@dataclass(frozen=True)
class PoseTrack:
    """PnP poses of a clip, with their fit and (where known) their error.

    Attributes:
        poses: (T, 7) ``[p, q XYZW]`` world frame, m; NaN rows where unsolved.
        rms_px: (T,) RMS reprojection error of the visible keypoints, px (NaN where unsolved).
        n_visible: (T,) int, visible keypoints per frame.
        solved: (T,) bool.
        rotation_error: (T,) the paper's 1 − ⟨q, q_true⟩² (sign-invariant), or None without ground truth.
        translation_error_m: (T,) ‖p − p_true‖, m, or None without ground truth.
    """

    poses: np.ndarray
    rms_px: np.ndarray
    n_visible: np.ndarray
    solved: np.ndarray
    rotation_error: np.ndarray | None = None
    translation_error_m: np.ndarray | None = None

    def with_ground_truth(self, true_poses: np.ndarray) -> PoseTrack:
        """The same track with errors against ``true_poses`` (T, 7) ``[p, q XYZW]`` world frame."""
        true_poses = np.asarray(true_poses, float)
        check_shape("true_poses", true_poses, self.poses.shape)
        rot = np.where(self.solved, quat_distance(np.nan_to_num(self.poses[:, 3:]), true_poses[:, 3:]), np.nan)
        trans = np.linalg.norm(self.poses[:, :3] - true_poses[:, :3], axis=1)
        return PoseTrack(self.poses, self.rms_px, self.n_visible, self.solved, rot, trans)

    def frames(self, start: int, stop: int) -> PoseTrack:
        """The track of frames ``start:stop`` (frames are solved independently, so this equals solving
        those frames alone)."""
        sl = slice(start, stop)
        return PoseTrack(self.poses[sl], self.rms_px[sl], self.n_visible[sl], self.solved[sl],
                         None if self.rotation_error is None else self.rotation_error[sl],
                         None if self.translation_error_m is None else self.translation_error_m[sl])

    def summary(self) -> dict[str, float]:
        """Medians over solved frames (rms_px, and the errors when known) and the solved fraction."""
        s = self.solved
        out = {"frames": float(len(s)), "solved_fraction": float(s.mean()),
               "median_rms_px": float(np.median(self.rms_px[s])) if s.any() else float("nan")}
        if self.rotation_error is not None and s.any():
            out["median_rotation_error"] = float(np.median(self.rotation_error[s]))
            out["median_translation_error_m"] = float(np.median(self.translation_error_m[s]))
        return out


def keypoints_px_to_poses(
    keypoints_px: np.ndarray,
    visible: np.ndarray,
    points_obj: np.ndarray,
    camera: Camera,
    min_visible: int = 4,
) -> PoseTrack:
    """PnP of every frame independently (see the module docstring).

    Args:
        keypoints_px: (T, 10, 2) px, NaN where invisible.
        visible: (T, 10) bool.
        points_obj: (10, 3) the object's keypoints, object frame, m.
        camera: intrinsics and distortion.
        min_visible: frames with fewer visible keypoints are left unsolved (at least 4: PnP without
            a start needs 4).
    """
    kp = np.asarray(keypoints_px, float)
    vis = np.asarray(visible)
    T = len(kp)
    check_shape("keypoints_px", kp, (T, N_KEYPOINTS, 2))
    check_shape("visible", vis, (T, N_KEYPOINTS))
    if vis.dtype != bool:
        raise ForceoptError("visible: must be a bool array")
    if min_visible < 4:
        raise ForceoptError(f"min_visible: PnP needs at least 4 points, got {min_visible}")
    if not vis.any():
        raise ForceoptError("keypoints: no keypoint is visible in any frame")
    poses = np.full((T, 7), np.nan)
    rms = np.full(T, np.nan)
    n_vis = vis.sum(1)
    for t in range(T):
        if n_vis[t] < min_visible:
            continue
        try:
            p, q, err = keypoints_px_to_pose(kp[t], vis[t], points_obj, camera)
        except ForceoptError:
            continue  # an unsolvable frame stays unsolved; the track goes on
        poses[t, :3], poses[t, 3:], rms[t] = p, q, err
    return PoseTrack(poses, rms, n_vis, np.isfinite(poses).all(1))


def sequence_poses(seq: Sequence, min_visible: int = 4) -> PoseTrack:
    """PnP poses of ``seq``'s frames, with errors against its true states when it has them."""
    track = keypoints_px_to_poses(seq.keypoints_px, seq.visible, seq.object.keypoints, seq.camera, min_visible)
    if seq.gt_states is not None:
        track = track.with_ground_truth(seq.gt_states[:, :7])
    return track
