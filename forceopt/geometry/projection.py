"""From an object pose to pixels: object -> world (= camera) frame -> distorted pinhole pixels.

Conventions: world frame = static camera frame (OpenCV axes x right, y down, z forward), metres;
p is the object's COM position in the world frame, q its orientation as a unit XYZW quaternion
(``x_world = R(q) @ x_object + p``); pixels (u, v) at the camera's resolution. Every function takes
numpy arrays or torch tensors (differentiable) and broadcasts over leading ``...`` dims of the pose.
"""

from __future__ import annotations

import numpy as np

from forceopt.errors import ForceoptError
from forceopt.geometry.camera import Camera
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.geometry.safe import is_torch

STATE_POS = slice(0, 3)
STATE_QUAT = slice(3, 7)


def _like(points, ref):
    """``points`` as the array type (and torch dtype/device) of ``ref``."""
    if is_torch(ref) and not is_torch(points):
        import torch

        return torch.as_tensor(np.asarray(points, float), dtype=ref.dtype, device=ref.device)
    if is_torch(ref) and (points.dtype != ref.dtype or points.device != ref.device):
        return points.to(dtype=ref.dtype, device=ref.device)  # e.g. float64 BodyBatch keypoints, float32 states
    return points


def object_to_world(points_obj, p, q):
    """Object-frame points under poses, in the world frame.

    Args:
        points_obj: (N, 3) object frame, m, shared by every pose; or (B, N, 3) per sample, B the
            first batch dim of the poses (a batch of different objects).
        p: (..., 3) COM position, world frame, m.
        q: (..., 4) unit XYZW orientation (object -> world).
    Returns:
        (..., N, 3) world frame, m: ``R(q) @ x + p`` for every point x.
    """
    if p.shape[-1:] != (3,) or q.shape[-1:] != (4,) or tuple(p.shape[:-1]) != tuple(q.shape[:-1]):
        raise ForceoptError(f"pose: expected p (..., 3) and q (..., 4) with equal batch dims, "
                            f"got {tuple(p.shape)} and {tuple(q.shape)}")
    lead = tuple(p.shape[:-1])
    if points_obj.ndim == 3 and points_obj.shape[-1] == 3:
        if not lead or lead[0] != points_obj.shape[0]:
            raise ForceoptError(f"points_obj: per-sample points {tuple(points_obj.shape)} need poses whose "
                                f"first batch dim is {points_obj.shape[0]}, got {tuple(p.shape)}")
        # (B, N, 3) -> (B, 1, ..., 1, N, 3): one point set per sample, broadcast over the other dims.
        points_obj = points_obj.reshape((points_obj.shape[0],) + (1,) * (len(lead) - 1) + tuple(points_obj.shape[1:]))
    elif points_obj.ndim != 2 or points_obj.shape[-1] != 3:
        raise ForceoptError(f"points_obj: expected shape (N, 3) or (B, N, 3), got {tuple(points_obj.shape)}")
    pts = _like(points_obj, q)
    R = unitquat_to_rotmat(q)  # (..., 3, 3)
    # (..., N, 3) = points (N, 3) @ Rᵀ (..., 3, 3) + p (..., 1, 3)
    Rt = R.transpose(-1, -2) if is_torch(R) else np.swapaxes(R, -1, -2)
    return pts @ Rt + p[..., None, :]


def pose_to_keypoints_px(p, q, points_obj, camera: Camera):
    """Distorted pixels of object points under poses.

    Args:
        p: (..., 3) COM position, world (= camera) frame, m.
        q: (..., 4) unit XYZW orientation.
        points_obj: (N, 3) object frame, m (e.g. ``RigidObject.keypoints``), or (B, N, 3) per sample.
        camera: intrinsics and Brown–Conrady distortion.
    Returns:
        (..., N, 2) pixels (u, v); meaningless where the point is not in front of the camera (see
        :func:`points_in_front`).
    """
    return camera.project(object_to_world(points_obj, p, q))


def state_to_keypoints_px(states, points_obj, camera: Camera):
    """Pixels of object points for simulator states.

    Args:
        states: (..., 13) ``[p(3), q(4) XYZW, v(3), ω(3)]``, world frame, SI, e.g. (B, T, 13).
        points_obj: (N, 3) object frame, m, or (B, N, 3) per sample (``BodyBatch.keypoints``).
    Returns:
        (..., N, 2) pixels (u, v).
    """
    if states.shape[-1:] != (13,):
        raise ForceoptError(f"states: expected shape (..., 13), got {tuple(states.shape)}")
    return pose_to_keypoints_px(states[..., STATE_POS], states[..., STATE_QUAT], points_obj, camera)


def points_in_front(points_world, min_depth: float = 1e-6):
    """(...,) bool: the world (= camera) frame points (..., 3), m, lie in front of the camera
    (depth z > ``min_depth``), where their projection is meaningful."""
    if points_world.shape[-1:] != (3,):
        raise ForceoptError(f"points_world: expected shape (..., 3), got {tuple(points_world.shape)}")
    return points_world[..., 2] > min_depth


def keypoints_px_to_pose(keypoints_px, visible, points_obj, camera: Camera, init=None, config=None):
    """Robust PnP with distortion: ``(keypoints_px (N, 2), visible (N,), points_obj (N, 3)) ->
    PnPResult(p (3,), q (4,), rms_px)``; see :func:`forceopt.geometry.pnp.keypoints_px_to_pose`."""
    # Lives in its own module (one concept each); imported lazily to keep this one light.
    from forceopt.geometry import pnp

    return pnp.keypoints_px_to_pose(keypoints_px, visible, points_obj, camera, init=init, config=config)
