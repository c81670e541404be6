"""Exterior penalty keeping every finger inside its friction cone (least_squares' default cone).

For finger k at frame t, with its world normal n = R(q_t) n_k taken at the *simulated* rotation of
the frame's start (so the cone moves with the object, exactly, with no reference trajectory), two
residuals √w·max(0, −n·f) (pulling) and √w·max(0, ‖f_t‖ − μ n·f) (slipping), N. ½·max(0, g)² is C¹, so
Gauss-Newton converges on it like on any other term, and a friction-saturated optimum (the usual
minimum-norm split) is reached in a few iterations — unlike a smooth interior parameterisation, which
reaches the cone's surface only asymptotically. The price: the cone holds to the balance of this
weight against the others, a violation of order (prior gradient)/w, ~1e-5 N at the default
w = 1e3 px²/N² (a stiffer 1e6 made least_squares crawl); :func:`forceopt.metrics.cone_violation` reports it for every fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from forceopt.conventions import N_CONTACTS
from forceopt.fit.costs.base import Residual, per_frame_jacobian
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams
from forceopt.geometry.kinematics import quat_to_rotmat_ca

# Regularises ‖f_t‖ at f_t = 0 (N); far below any force that matters.
_EPS_N = 1e-9


def _soft_hinge(g, width: float):
    """width·log(1 + exp(g/width)): a C∞ max(0, g) (overflow-safe); width 0 gives the exact hinge."""
    if width <= 0:
        return ca.fmax(0.0, g)
    z = g / width
    return width * (ca.fmax(z, 0.0) + ca.log1p(ca.exp(-ca.fabs(z))))


def build_cone_penalty(mu: float, width: float = 0.0) -> ca.Function:
    """CasADi ``g(q (4), forces (3K), normals_obj (3K)) -> (viol (2K), d/dq (2K,4), d/dforces (2K,3K))``,
    viol = [max(0, −n·f), max(0, ‖f_t‖ − μ n·f)] per finger (normals rotated by R(q))."""
    q = ca.SX.sym("q", 4)
    f = ca.SX.sym("forces", 3 * N_CONTACTS)
    n_obj = ca.SX.sym("normals", 3 * N_CONTACTS)
    R = quat_to_rotmat_ca(q)
    rows = []
    for k in range(N_CONTACTS):
        fk = f[3 * k:3 * k + 3]
        n = R @ n_obj[3 * k:3 * k + 3]
        fn = ca.dot(n, fk)
        ft = ca.sqrt(ca.sumsqr(fk - fn * n) + _EPS_N**2)
        rows += [_soft_hinge(-fn, width), _soft_hinge(ft - mu * fn, width)]
    g = ca.vertcat(*rows)
    return ca.Function("cone_penalty", [q, f, n_obj], [g, ca.jacobian(g, q), ca.jacobian(g, f)])


@dataclass
class ConePenalty:
    """weight: px²/N²; normals_obj: (K, 3) inward unit normals at the contacts, object frame; mu ≥ 0."""

    weight: float
    normals_obj: np.ndarray
    mu: float
    width: float = 0.0
    name: str = "cone_penalty"
    needs_trajectory: bool = True
    fn: ca.Function | None = field(default=None, repr=False)  # prebuilt build_cone_penalty(mu, width)
    _fn: ca.Function = field(init=False, repr=False)

    def __post_init__(self):
        self._fn = self.fn or build_cone_penalty(self.mu, self.width)

    def __getstate__(self):  # CasADi functions do not pickle: rebuild on load
        d = dict(self.__dict__)
        d.pop("_fn", None)
        d["fn"] = None
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._fn = build_cone_penalty(self.mu, self.width)

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        T1 = params.n_transitions
        s = np.sqrt(self.weight)
        fmap = self._fn.map(T1)
        q = traj.states[:-1, 3:7].T  # rotation at the start of each frame
        g, dq, df = fmap(q, params.forces.reshape(T1, -1).T, np.tile(self.normals_obj.reshape(-1, 1), (1, T1)))
        g = np.asarray(g, float).T  # (T−1, 2K)
        values = s * g.ravel()
        J = None
        if jacobian:
            nk = 2 * N_CONTACTS
            dq = np.asarray(dq, float).reshape(nk, T1, 4).transpose(1, 0, 2)  # (T−1, 2K, 4)
            df = np.asarray(df, float).reshape(nk, T1, 3 * N_CONTACTS).transpose(1, 0, 2)
            J = s * per_frame_jacobian(dq, df, traj).reshape(T1 * nk, -1)
        return Residual(self.name, values, J)
