"""Robust reprojection error of the visible keypoints, px at the camera's resolution (1920×1080).

Residuals: for every simulated frame t = 1..T−1 (frame 0 is the given initial pose) and every keypoint
j visible there, the robustified 2D error ``w(‖e‖²)·e`` with ``e = π(R_t k_j + p_t) − l_tj`` (px; see
:mod:`forceopt.fit.costs.robust`). Invisible keypoints contribute no residual, so a frame with fewer
than 3 visible keypoints simply constrains the fit less (it never makes the problem ill-posed on its
own: the dynamics tie it to its neighbours); a sequence with no visible keypoint in any simulated
frame is an error.

The projection and its pose Jacobian (20, 7) are one CasADi function of (p, q) with the camera and
the object's keypoints as constants — exact AD, microseconds per frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from forceopt.errors import ForceoptError, check_shape
from forceopt.fit.costs.base import Residual
from forceopt.fit.costs.robust import robustify
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams
from forceopt.geometry.camera import Camera
from forceopt.geometry.kinematics import quat_to_rotmat_ca


def build_projection(camera: Camera, points_obj: np.ndarray) -> ca.Function:
    """CasADi ``f(pose (7,) [p, q xyzw]) -> (px (N·2,) row-major (u, v), d px / d pose (2N, 7))``.

    Same model as :meth:`forceopt.geometry.camera.Camera.project` (Brown–Conrady, OpenCV order).
    """
    pose = ca.SX.sym("pose", 7)
    R = quat_to_rotmat_ca(pose[3:7])
    rows = []
    for X in np.asarray(points_obj, float):
        P = R @ ca.DM(X) + pose[0:3]
        rows += list(camera.project_xyz(P[0], P[1], P[2]))
    px = ca.vertcat(*rows)
    return ca.Function("project", [pose], [px, ca.jacobian(px, pose)], ["pose"], ["px", "d_pose"])


@dataclass
class ReprojectionTerm:
    """Robust reprojection residuals (see the module docstring).

    Attributes:
        camera, points_obj: the camera and the object's (N, 3) keypoints, object frame, m.
        keypoints_px: (T, N, 2) annotations, px (NaN where invisible).
        visible: (T, N) bool.
        loss, scale_px: robust loss name and scale (px).
    """

    camera: Camera
    points_obj: np.ndarray
    keypoints_px: np.ndarray
    visible: np.ndarray
    loss: str = "soft_l1"
    scale_px: float = 5.0
    name: str = "reprojection"
    needs_trajectory: bool = True
    projection: ca.Function | None = field(default=None, repr=False)  # prebuilt build_projection(...)
    _project: ca.Function = field(init=False, repr=False)

    def __post_init__(self):
        T, N = self.visible.shape
        check_shape("keypoints_px", self.keypoints_px, (T, N, 2))
        check_shape("points_obj", self.points_obj, (N, 3))
        if not self.visible[1:].any():
            raise ForceoptError("keypoints: no keypoint is visible in any frame after the first; "
                                "nothing to fit")
        self._project = self.projection or build_projection(self.camera, self.points_obj)

    def __getstate__(self):  # CasADi functions do not pickle: rebuild on load
        d = dict(self.__dict__)
        d.pop("_project", None)
        d["projection"] = None
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._project = build_projection(self.camera, self.points_obj)

    def project(self, states: np.ndarray, jacobian: bool = False):
        """(T, N, 2) px of states (T, 13); with ``jacobian`` also (T, 2N, 7) d px / d pose."""
        f = self._project.map(states.shape[0])
        px, J = f(states[:, :7].T)
        px = np.asarray(px, float).T.reshape(states.shape[0], -1, 2)
        if not jacobian:
            return px
        # map() stacks the (2N, 7) Jacobians horizontally: (2N, 7·T).
        J = np.asarray(J, float).reshape(-1, states.shape[0], 7).transpose(1, 0, 2)
        return px, J

    def errors_px(self, states: np.ndarray) -> np.ndarray:
        """(T, N) Euclidean keypoint errors, px, NaN where invisible."""
        px = self.project(states)
        err = np.linalg.norm(px - self.keypoints_px, axis=-1)
        return np.where(self.visible, err, np.nan)

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        states = traj.states
        vis = self.visible.copy()
        vis[0] = False  # frame 0 is the given initial pose, not simulated
        t_idx, j_idx = np.nonzero(vis)
        if jacobian:
            px, Jp = self.project(states, jacobian=True)
        else:
            px = self.project(states)
        e = px[t_idx, j_idx] - self.keypoints_px[t_idx, j_idx]  # (M, 2)
        r, dr_de = robustify(e, self.loss, self.scale_px)
        J = None
        if jacobian:
            if traj.d_params is None:
                raise ForceoptError("reprojection: the trajectory carries no Jacobian")
            # d px_tj / dθ = (d px / d pose)_t[rows of j] @ (d pose_t / dθ)
            de_dpose = Jp.reshape(states.shape[0], -1, 2, 7)[t_idx, j_idx]  # (M, 2, 7)
            dpose = traj.d_params[t_idx, :7, :]  # (M, 7, nθ)
            J = np.einsum("mab,mbc,mcn->man", dr_de, de_dpose, dpose).reshape(-1, dpose.shape[-1])
        return Residual(self.name, r.ravel(), J)
