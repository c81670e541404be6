"""Rotations (quaternions xyzw), the distorted pinhole camera, and keypoint projection.

Conventions, for the whole package: quaternions are (x, y, z, w) and unit; rotation matrices act on
column vectors; the world frame is the static camera frame with OpenCV axes (x right, y down,
z forward); SI units; pixels at the camera's full resolution.
"""

from forceopt.geometry.camera import DATASETFORCE_CAMERA, Camera
from forceopt.geometry.pnp import PnPConfig, PnPResult, keypoints_px_to_pose
from forceopt.geometry.projection import (
    object_to_world,
    points_in_front,
    pose_to_keypoints_px,
    state_to_keypoints_px,
)
from forceopt.geometry.rotations import (
    IDENTITY_QUAT,
    quat_apply,
    quat_canonical,
    quat_conjugate,
    quat_distance,
    quat_multiply,
    quat_normalize,
    random_unitquat,
    rotmat_to_unitquat,
    rotvec_to_unitquat,
    unitquat_to_rotmat,
    unitquat_to_rotvec,
)
from forceopt.geometry.safe import safe_norm, safe_normalize

__all__ = [
    "DATASETFORCE_CAMERA",
    "IDENTITY_QUAT",
    "Camera",
    "PnPConfig",
    "PnPResult",
    "keypoints_px_to_pose",
    "object_to_world",
    "points_in_front",
    "pose_to_keypoints_px",
    "quat_apply",
    "quat_canonical",
    "quat_conjugate",
    "quat_distance",
    "quat_multiply",
    "quat_normalize",
    "random_unitquat",
    "rotmat_to_unitquat",
    "rotvec_to_unitquat",
    "safe_norm",
    "safe_normalize",
    "state_to_keypoints_px",
    "unitquat_to_rotmat",
    "unitquat_to_rotvec",
]
