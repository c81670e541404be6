"""Projection: pinhole limit, OpenCV distortion equations, batching, torch gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forceopt.errors import ForceoptError
from forceopt.geometry import (
    DATASETFORCE_CAMERA,
    Camera,
    object_to_world,
    points_in_front,
    pose_to_keypoints_px,
    random_unitquat,
    state_to_keypoints_px,
    unitquat_to_rotmat,
)
from tests.common import assert_close, rng

NO_DIST = Camera(k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0)


def _opencv_project(X, cam: Camera):
    """Independent per-point transcription of OpenCV's projectPoints (docs of calib3d):
    x' = X/Z, y' = Y/Z; r² = x'² + y'²;
    x'' = x'(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x'y' + p2 (r² + 2x'²);
    y'' = y'(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y'²) + 2 p2 x'y'; u = fx x'' + cx, v = fy y'' + cy."""
    out = []
    for Xw, Yw, Zw in X.reshape(-1, 3):
        xp, yp = Xw / Zw, Yw / Zw
        r2 = xp ** 2 + yp ** 2
        rad = 1 + cam.k1 * r2 + cam.k2 * r2 ** 2 + cam.k3 * r2 ** 3
        xpp = xp * rad + 2 * cam.p1 * xp * yp + cam.p2 * (r2 + 2 * xp ** 2)
        ypp = yp * rad + cam.p1 * (r2 + 2 * yp ** 2) + 2 * cam.p2 * xp * yp
        out.append([cam.fx * xpp + cam.cx, cam.fy * ypp + cam.cy])
    return np.array(out).reshape(X.shape[:-1] + (2,))


@pytest.fixture
def scene():
    g = rng(0)
    n = 12
    p = np.stack([g.uniform(-0.3, 0.3, n), g.uniform(-0.2, 0.2, n), g.uniform(0.6, 1.2, n)], -1)
    q = random_unitquat(n, g)
    pts = g.uniform(-0.1, 0.1, (10, 3))
    return p, q, pts


def test_object_to_world_is_rigid_transform(scene):
    p, q, pts = scene
    w = object_to_world(pts, p, q)
    assert w.shape == (12, 10, 3)
    R = unitquat_to_rotmat(q)
    for b in range(12):
        assert_close(w[b], pts @ R[b].T + p[b], atol=1e-14)


def test_zero_distortion_is_plain_pinhole(scene):
    p, q, pts = scene
    X = object_to_world(pts, p, q)
    px = pose_to_keypoints_px(p, q, pts, NO_DIST)
    K = NO_DIST.K
    h = X @ K.T
    assert_close(px, h[..., :2] / h[..., 2:], atol=1e-9)


def test_distortion_matches_opencv_equations(scene):
    p, q, pts = scene
    X = object_to_world(pts, p, q)
    assert_close(pose_to_keypoints_px(p, q, pts, DATASETFORCE_CAMERA), _opencv_project(X, DATASETFORCE_CAMERA),
                 atol=1e-9)
    # the principal point is a fixed point of every distortion
    assert_close(DATASETFORCE_CAMERA.project(np.array([0.0, 0.0, 2.0])), np.array([966.849, 551.915]))


def test_state_to_keypoints_and_batch_dims(scene):
    p, q, pts = scene
    states = np.concatenate([p, q, np.zeros((12, 6))], -1).reshape(3, 4, 13)
    px = state_to_keypoints_px(states, pts, DATASETFORCE_CAMERA)
    assert px.shape == (3, 4, 10, 2)
    assert_close(px.reshape(12, 10, 2), pose_to_keypoints_px(p, q, pts, DATASETFORCE_CAMERA))
    with pytest.raises(ForceoptError, match=r"states: expected shape \(\.\.\., 13\)"):
        state_to_keypoints_px(states[..., :7], pts, DATASETFORCE_CAMERA)
    with pytest.raises(ForceoptError, match="points_obj"):
        pose_to_keypoints_px(p, q, pts[:, :2], DATASETFORCE_CAMERA)


def test_torch_matches_numpy(scene):
    p, q, pts = scene
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)
    out = pose_to_keypoints_px(t(p), t(q), pts, DATASETFORCE_CAMERA)  # numpy points, torch pose
    assert isinstance(out, torch.Tensor)
    assert_close(out, pose_to_keypoints_px(p, q, pts, DATASETFORCE_CAMERA), atol=1e-9)


def test_torch_gradient_matches_central_differences(scene):
    p, q, pts = scene
    p, q = p[:3], q[:3]
    w = rng(1).normal(size=(3, 10, 2))

    def f(pp, qq, kk):  # the torch function itself, in float64, evaluated without autograd
        t = [torch.as_tensor(a, dtype=torch.float64) for a in (pp, qq, kk)]
        return float((pose_to_keypoints_px(*t, DATASETFORCE_CAMERA) * torch.as_tensor(w)).sum())

    tp, tq, tk = (torch.tensor(a, dtype=torch.float64, requires_grad=True) for a in (p, q, pts))
    (pose_to_keypoints_px(tp, tq, tk, DATASETFORCE_CAMERA) * torch.as_tensor(w)).sum().backward()
    h = 1e-6
    for tensor, arr, which in ((tp, p, 0), (tq, q, 1), (tk, pts, 2)):
        fd = np.zeros_like(arr)
        for idx in np.ndindex(arr.shape):
            plus, minus = [p.copy(), q.copy(), pts.copy()], [p.copy(), q.copy(), pts.copy()]
            plus[which][idx] += h
            minus[which][idx] -= h
            fd[idx] = (f(*plus) - f(*minus)) / (2 * h)
        # q is not re-normalised (roma's formula on R⁴), so differences are taken off the unit sphere too
        assert_close(tensor.grad, fd, atol=1e-4, rtol=1e-6, what=f"d/d{['p', 'q', 'points'][which]}")


def test_points_in_front():
    X = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 1.0, 0.0]])
    assert points_in_front(X).tolist() == [True, False, False]
