"""Temporal-smoothness prior: residuals √w · (F_{t+1,k} − F_{t,k}) (N), cost in px².

Fingers change their force gradually between video frames; this term penalises frame-to-frame jumps.
It leaves a *constant* internal squeeze undetermined, so it is always paired with (a little of) the
magnitude prior (see :class:`forceopt.fit.config.Prior`).

Frame: ``"world"`` (default) compares world components; ``"body"`` compares each finger's force in the
object frame at each frame's start, √w·(R_{t+1}ᵀ F_{t+1,k} − R_tᵀ F_{t,k}), with R_t the *simulated*
rotation (so the term follows the trajectory exactly, like the cone penalty). Body frame suits a steady
squeeze (a grip turns with the object) but charges the share of each finger that carries the load,
whose largest part (gravity) is fixed in the world; on the benchmark world did better
(results/README.md, "the smoothness frame"). Hence world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from forceopt.conventions import FORCE_FRAMES, N_CONTACTS
from forceopt.errors import check_choice
from forceopt.fit.costs.base import Residual, per_frame_jacobian
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams, force_slice
from forceopt.geometry.kinematics import quat_to_rotmat_ca


def build_to_body() -> ca.Function:
    """CasADi ``h(q (4), forces (3K)) -> (R(q)ᵀ f (3K), d/dq (3K, 4), d/dforces (3K, 3K))``."""
    q = ca.SX.sym("q", 4)
    f = ca.SX.sym("forces", 3 * N_CONTACTS)
    Rt = quat_to_rotmat_ca(q).T
    b = ca.vertcat(*[Rt @ f[3 * k:3 * k + 3] for k in range(N_CONTACTS)])
    return ca.Function("forces_to_body", [q, f], [b, ca.jacobian(b, q), ca.jacobian(b, f)])


@dataclass
class SmoothnessPrior:
    """weight: px²/N²; frame: "world" or "body" (module docstring)."""

    weight: float
    frame: str = "world"
    name: str = "smoothness"
    needs_trajectory: bool = field(init=False)
    _fn: ca.Function | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        check_choice("smooth_frame", self.frame, FORCE_FRAMES)
        self.needs_trajectory = self.frame == "body"

    def __getstate__(self):  # CasADi functions do not pickle: rebuilt on first use
        return {k: v for k, v in self.__dict__.items() if k != "_fn"} | {"_fn": None}

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        s = np.sqrt(self.weight)
        T1 = params.n_transitions
        F = params.forces.reshape(T1, -1)  # (T−1, 3K)
        n = F.shape[1]
        if self.frame == "world":
            values = s * (F[1:] - F[:-1]).ravel()
            J = None
            if jacobian:
                # D: (T−2, T−1) first-difference matrix, Kronecker with the per-frame identity.
                D = np.eye(T1, k=1)[:-1] - np.eye(T1)[:-1]
                J = np.zeros((values.size, PhysicalParams.size(T1)))
                J[:, force_slice(T1)] = s * np.kron(D, np.eye(n))
            return Residual(self.name, values, J)
        if self._fn is None:
            self._fn = build_to_body()
        b, dq, df = self._fn.map(T1)(traj.states[:-1, 3:7].T, F.T)
        b = np.asarray(b, float).T  # (T−1, 3K) object-frame forces
        values = s * (b[1:] - b[:-1]).ravel()
        J = None
        if jacobian:
            dq = np.asarray(dq, float).reshape(n, T1, 4).transpose(1, 0, 2)  # (T−1, 3K, 4)
            df = np.asarray(df, float).reshape(n, T1, n).transpose(1, 0, 2)  # (T−1, 3K, 3K)
            Jb = per_frame_jacobian(dq, df, traj)  # (T−1, 3K, nθ) of the object-frame forces
            J = s * (Jb[1:] - Jb[:-1]).reshape(-1, Jb.shape[-1])
        return Residual(self.name, values, J)
