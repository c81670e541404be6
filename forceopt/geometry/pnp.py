"""Perspective-n-point with lens distortion: an object pose from its annotated 2D keypoints.

The pose minimises the robust (soft-L1) reprojection error of the visible keypoints through the
distorted camera (:meth:`Camera.project`), by ``scipy.optimize.least_squares`` over (rotation
vector, translation). The start is ``init`` when given; else a DLT on undistorted points (≥ 6
points). A multi-start over the 24 axis-aligned rotations (screened loosely, the best few refined)
cross-checks that start when it fits badly, when fewer than 8 points are visible, or when they are
nearly coplanar (where the DLT degenerates), and replaces it when there are only 4–5 points (DLT
needs 6; a hand-written EPnP was not worth its length here). The lowest robust cost wins. No OpenCV.

Conventions: world = camera frame (OpenCV axes), p the object-frame origin (COM) in it, m; q unit
XYZW with ``x_cam = R(q) x_obj + p``; pixels at the camera's resolution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from forceopt.errors import ForceoptError, check_finite, check_shape
from forceopt.geometry.camera import Camera
from forceopt.geometry.kinematics import skew


@dataclass(frozen=True)
class PnPConfig:
    """Solver settings. ``f_scale_px``: soft-L1 scale (residuals beyond it count ~linearly);
    ``good_rms_px``: a DLT/init start whose median point error is worse than this triggers the
    multi-start."""

    f_scale_px: float = 2.0
    loss: str = "soft_l1"  # any scipy least_squares loss; "linear" is plain least squares
    good_rms_px: float = 5.0
    tol: float = 1e-12
    max_nfev: int = 200
    coarse_tol: float = 1e-4  # multi-start candidates are screened loosely, the best one refined
    coarse_max_nfev: int = 30
    n_refined: int = 4  # how many of the best screened starts are refined
    min_points_dlt: int = 8  # with fewer visible points the DLT start is always cross-checked
    min_planarity: float = 0.1  # smallest/largest spread of the points below which DLT is cross-checked


class PnPResult(NamedTuple):
    """p (3,) m, camera frame; q (4,) unit XYZW, w ≥ 0; rms_px: RMS reprojection error over visible points."""

    p: np.ndarray
    q: np.ndarray
    rms_px: float


class _Fit(NamedTuple):
    x: np.ndarray  # (6,) rotvec, translation
    cost: float  # robust (soft-L1) cost; inf when a point ends up behind the camera
    rms_px: float
    median_px: float  # median point error: robust to outliers, decides whether to multi-start


def _residuals(x, pts, px, camera):
    R = Rotation.from_rotvec(x[:3]).as_matrix()
    return (camera.project(pts @ R.T + x[3:]) - px).ravel()


def _jacobian(x, pts, px, camera: Camera):
    """(2N, 6) analytic d residuals / d (rotvec, t).

    Hand-written because finite differences made the multi-start ~7x slower: chain rule of
    OpenCV's distortion (d pixel / d camera point) and d(exp(r) X)/dr = -[R X]x J_l(r), with the
    left Jacobian of SO(3) J_l = I + (1 - cos θ)/θ² [r]x + (θ - sin θ)/θ³ [r]x² (Taylor near θ = 0).
    """
    r, t = x[:3], x[3:]
    R = Rotation.from_rotvec(r).as_matrix()
    RX = pts @ R.T
    P = RX + t
    X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
    xn, yn = X / Z, Y / Z
    r2 = xn * xn + yn * yn
    c = camera
    rad = 1 + r2 * (c.k1 + r2 * (c.k2 + r2 * c.k3))
    drad = c.k1 + r2 * (2 * c.k2 + 3 * c.k3 * r2)
    dxd_dx = rad + 2 * xn * xn * drad + 2 * c.p1 * yn + 6 * c.p2 * xn
    dxd_dy = 2 * xn * yn * drad + 2 * c.p1 * xn + 2 * c.p2 * yn
    dyd_dx = 2 * xn * yn * drad + 2 * c.p1 * xn + 2 * c.p2 * yn
    dyd_dy = rad + 2 * yn * yn * drad + 6 * c.p1 * yn + 2 * c.p2 * xn
    # d(xn, yn)/dP: (N, 2, 3)
    dn = np.zeros((len(P), 2, 3))
    dn[:, 0, 0], dn[:, 0, 2] = 1 / Z, -X / (Z * Z)
    dn[:, 1, 1], dn[:, 1, 2] = 1 / Z, -Y / (Z * Z)
    dd = np.stack([np.stack([c.fx * dxd_dx, c.fx * dxd_dy], -1), np.stack([c.fy * dyd_dx, c.fy * dyd_dy], -1)], -2)
    dpix_dP = dd @ dn  # (N, 2, 3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-4:
        a, b = 0.5 - theta ** 2 / 24, 1 / 6 - theta ** 2 / 120
    else:
        a, b = (1 - np.cos(theta)) / theta ** 2, (theta - np.sin(theta)) / theta ** 3
    K = skew(r)
    Jl = np.eye(3) + a * K + b * K @ K
    dP_dr = -skew(RX) @ Jl  # (N, 3, 3)
    J = np.concatenate([dpix_dP @ dP_dr, dpix_dP], axis=-1)  # (N, 2, 6)
    return J.reshape(-1, 6)


def _refine(x0, pts, px, camera, cfg: PnPConfig, coarse: bool = False):
    tol = cfg.coarse_tol if coarse else cfg.tol
    sol = least_squares(_residuals, x0, args=(pts, px, camera), loss=cfg.loss, f_scale=cfg.f_scale_px,
                        method="trf", jac=_jacobian, xtol=tol, ftol=tol, gtol=tol,
                        max_nfev=cfg.coarse_max_nfev if coarse else cfg.max_nfev)
    x = sol.x
    R = Rotation.from_rotvec(x[:3]).as_matrix()
    in_front = bool(((pts @ R.T + x[3:])[:, 2] > 0).all())
    res = _residuals(x, pts, px, camera).reshape(-1, 2)
    return _Fit(x, float(sol.cost) if in_front else np.inf, float(np.sqrt(np.mean(res ** 2))),
                float(np.median(np.linalg.norm(res, axis=1))))


def _dlt_start(pts, xy):
    """(6,) rotvec+translation from the linear DLT of x ~ [R | t] X on normalised coordinates."""
    n = len(pts)
    A = np.zeros((2 * n, 12))
    Xh = np.hstack([pts, np.ones((n, 1))])
    A[0::2, 0:4], A[0::2, 8:12] = Xh, -xy[:, :1] * Xh
    A[1::2, 4:8], A[1::2, 8:12] = Xh, -xy[:, 1:] * Xh
    P = np.linalg.svd(A)[2][-1].reshape(3, 4)
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    U, S, Vt = np.linalg.svd(P[:, :3])
    R = U @ Vt  # nearest rotation (det +1 since det P[:, :3] > 0)
    t = P[:, 3] / S.mean()
    return np.concatenate([Rotation.from_matrix(R).as_rotvec(), t])


def _multi_starts(pts, xy):
    """24 starts: every axis-aligned rotation, translation from a weak-perspective estimate."""
    rms3 = np.sqrt(np.mean(np.sum((pts - pts.mean(0)) ** 2, axis=1)))
    rms2 = np.sqrt(np.mean(np.sum((xy - xy.mean(0)) ** 2, axis=1)))
    z = max(rms3 * np.sqrt(2.0 / 3.0) / max(rms2, 1e-9), 1e-3)
    t = np.array([xy[:, 0].mean() * z, xy[:, 1].mean() * z, z])
    starts = []
    for R in Rotation.create_group("O"):
        t_r = t - R.apply(pts.mean(0))  # put the rotated centroid on the viewing ray
        starts.append(np.concatenate([R.as_rotvec(), t_r]))
    return starts


def keypoints_px_to_pose(keypoints_px, visible, points_obj, camera: Camera, init=None,
                         config: PnPConfig | None = None) -> PnPResult:
    """Object pose from keypoint pixels (robust nonlinear PnP with distortion).

    Args:
        keypoints_px: (N, 2) annotated pixels; entries of invisible points are ignored (may be NaN).
        visible: (N,) bool, which annotations to use.
        points_obj: (N, 3) the same keypoints in the object frame, m.
        camera: intrinsics and distortion.
        init: optional (p (3,), q (4,)) start, camera frame.
    Returns:
        PnPResult(p, q, rms_px).
    Raises:
        ForceoptError: bad shapes, fewer than 3 visible points (4 without ``init``), non-finite input.
    """
    cfg = config or PnPConfig()
    px_all = np.asarray(keypoints_px, dtype=float)
    vis = np.asarray(visible, dtype=bool)
    pts_all = np.asarray(points_obj, dtype=float)
    check_shape("points_obj", pts_all, (None, 3))
    n = len(pts_all)
    check_shape("keypoints_px", px_all, (n, 2))
    check_shape("visible", vis, (n,))
    need = 3 if init is not None else 4
    if vis.sum() < need:
        raise ForceoptError(f"visible: PnP needs at least {need} visible keypoints"
                            f"{' (3 with init)' if init is None else ''}, got {int(vis.sum())}")
    px, pts = px_all[vis], pts_all[vis]
    check_finite("keypoints_px (visible)", px)
    check_finite("points_obj", pts)
    xy = camera.pixels_to_normalized(px)

    if init is not None:
        p0, q0 = (np.asarray(a, dtype=float) for a in init)
        check_shape("init p", p0, (3,))
        check_shape("init q", q0, (4,))
        starts = [np.concatenate([Rotation.from_quat(q0).as_rotvec(), p0])]
    elif len(pts) >= 6:
        starts = [_dlt_start(pts, xy)]
    else:
        starts = []
    fits = [_refine(x0, pts, px, camera, cfg) for x0 in starts]
    # the DLT start is trustworthy only with enough well-spread (non-planar) points
    sv = np.linalg.svd(pts - pts.mean(0), compute_uv=False)
    well_posed = init is not None or (len(pts) >= cfg.min_points_dlt and sv[2] >= cfg.min_planarity * sv[0])
    good = well_posed and np.isfinite(fits[0].cost) and fits[0].median_px <= cfg.good_rms_px
    if not good and len(pts) >= 4:
        screened = [_refine(x0, pts, px, camera, cfg, coarse=True) for x0 in _multi_starts(pts, xy)]
        screened.sort(key=lambda f: f.cost)
        fits += [_refine(f.x, pts, px, camera, cfg) for f in screened[: cfg.n_refined]]
    best = min(fits, key=lambda f: f.cost)
    if not np.isfinite(best.cost):
        raise ForceoptError("PnP: no pose puts every visible keypoint in front of the camera")
    q = Rotation.from_rotvec(best.x[:3]).as_quat()
    return PnPResult(best.x[3:].copy(), -q if q[3] < 0 else q, best.rms_px)
