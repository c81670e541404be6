"""PnP with distortion: exact recovery, noise, outliers, few points with init, and its errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize._numdiff import approx_derivative

from forceopt.errors import ForceoptError
from forceopt.geometry import (
    DATASETFORCE_CAMERA,
    keypoints_px_to_pose,
    pnp,
    pose_to_keypoints_px,
    projection,
    quat_distance,
)
from forceopt.geometry.rotations import quat_multiply, random_unitquat, rotvec_to_unitquat
from forceopt.objects import get_object
from tests.common import assert_close, rng

CAM = DATASETFORCE_CAMERA


def _pose(g):
    q = random_unitquat(1, g)[0]
    p = np.array([g.uniform(-0.2, 0.2), g.uniform(-0.1, 0.1), g.uniform(0.6, 1.0)])
    return p, q


def _mask(g, n_visible):
    vis = np.zeros(10, dtype=bool)
    vis[g.permutation(10)[:n_visible]] = True
    return vis


def test_undistortion_inverts_projection():
    g = rng(0)
    X = np.stack([g.uniform(-0.8, 0.8, 500), g.uniform(-0.45, 0.45, 500), np.ones(500)], -1)
    assert_close(CAM.pixels_to_normalized(CAM.project(X)), X[:, :2], atol=1e-12)


def test_analytic_jacobian_matches_central_differences():
    g = rng(1)
    pts = g.uniform(-0.1, 0.1, (10, 3))
    px = g.normal(size=(10, 2))
    for r in (np.zeros(3), np.array([1e-6, -2e-6, 0.0]), g.normal(size=3), np.array([0.0, 0.0, 3.0])):
        x = np.concatenate([r, [0.1, -0.05, 0.8]])
        fd = approx_derivative(lambda x_: pnp._residuals(x_, pts, px, CAM), x, method="3-point")
        assert_close(pnp._jacobian(x, pts, px, CAM), fd, atol=1e-9 * np.abs(fd).max())


@pytest.mark.parametrize("name,n_visible", [("standin_035_power_drill", 10), ("standin_048_hammer", 10),
                                            ("standin_027_skillet", 6), ("novel_duck", 4)])
def test_noise_free_recovery(name, n_visible):
    g = rng(2)
    kp = get_object(name).keypoints
    for _ in range(2):
        p, q = _pose(g)
        px = pose_to_keypoints_px(p, q, kp, CAM)
        vis = _mask(g, n_visible)
        px[~vis] = np.nan  # invisible annotations are ignored
        res = keypoints_px_to_pose(px, vis, kp, CAM)
        assert np.linalg.norm(res.p - p) <= 1e-6
        assert quat_distance(res.q, q) <= 1e-12  # sin²(θ/2): θ ≤ 2e-6 rad
        assert res.q[3] >= 0 and res.rms_px < 1e-6


@pytest.mark.parametrize("n_visible", [10, 6])
def test_one_pixel_noise(n_visible):
    g = rng(3)
    kp = get_object("standin_019_pitcher_base").keypoints
    for _ in range(3):
        p, q = _pose(g)
        px = pose_to_keypoints_px(p, q, kp, CAM) + g.normal(size=(10, 2))
        res = keypoints_px_to_pose(px, _mask(g, n_visible), kp, CAM)
        # at ~0.8 m with f ≈ 1070 px, 1 px ≈ 0.75 mm laterally; depth is worse determined
        assert np.linalg.norm(res.p - p) < 0.02
        assert quat_distance(res.q, q) < 1e-3  # ≈ 3.6°
        assert 0.2 < res.rms_px < 2.0


def test_robust_to_one_outlier():
    g = rng(4)
    kp = get_object("standin_006_mustard_bottle").keypoints
    p, q = _pose(g)
    px = pose_to_keypoints_px(p, q, kp, CAM) + 0.5 * g.normal(size=(10, 2))
    px[3] += [120.0, -80.0]
    vis = np.ones(10, bool)
    robust = keypoints_px_to_pose(px, vis, kp, CAM)
    plain = keypoints_px_to_pose(px, vis, kp, CAM, config=pnp.PnPConfig(loss="linear"))
    err_robust, err_plain = np.linalg.norm(robust.p - p), np.linalg.norm(plain.p - p)
    assert err_robust < 0.02 and quat_distance(robust.q, q) < 1e-4
    assert err_robust < 0.5 * err_plain, (err_robust, err_plain)
    # the outlier keeps its large residual instead of being spread over the inliers
    resid = np.linalg.norm(pose_to_keypoints_px(robust.p, robust.q, kp, CAM) - px, axis=1)
    assert resid[3] > 100 and np.delete(resid, 3).max() < 5


def test_three_points_with_init():
    g = rng(5)
    kp = get_object("standin_072-a_toy_airplane").keypoints
    p, q = _pose(g)
    px = pose_to_keypoints_px(p, q, kp, CAM)
    vis = _mask(g, 3)
    init = (p + [0.01, -0.01, 0.02], quat_multiply(rotvec_to_unitquat(np.array([0.05, -0.03, 0.04])), q))
    res = keypoints_px_to_pose(px, vis, kp, CAM, init=init)
    assert np.linalg.norm(res.p - p) <= 1e-6 and quat_distance(res.q, q) <= 1e-12
    via_projection = projection.keypoints_px_to_pose(px, vis, kp, CAM, init=init)
    assert_close(via_projection.p, res.p, atol=1e-15)


def test_errors():
    kp = get_object("standin_005_tomato_soup_can").keypoints
    px = np.zeros((10, 2))
    init = (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    with pytest.raises(ForceoptError, match="at least 3 visible keypoints, got 2"):
        keypoints_px_to_pose(px, _mask(rng(6), 2), kp, CAM, init=init)
    with pytest.raises(ForceoptError, match=r"at least 4 visible keypoints \(3 with init\), got 3"):
        keypoints_px_to_pose(px, _mask(rng(6), 3), kp, CAM)
    with pytest.raises(ForceoptError, match=r"keypoints_px: expected shape \(10, 2\)"):
        keypoints_px_to_pose(np.zeros((9, 2)), np.ones(9, bool), kp, CAM)
    bad = px.copy()
    bad[0] = np.nan
    with pytest.raises(ForceoptError, match="keypoints_px"):
        keypoints_px_to_pose(bad, np.ones(10, bool), kp, CAM)
