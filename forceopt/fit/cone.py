"""Friction cones of the fingers, and the three ways a fit parameterises a finger's force.

Cone of finger k at frame t (normal n world frame, unit, pointing INTO the object):
    n·f ≥ 0  and  ‖f − (n·f) n‖ ≤ μ n·f.

Force parameterisations (m variables per finger per frame; f = map(w), with its Jacobian):

- :class:`ComponentForces` (m = 3): the world components themselves. IPOPT uses it and keeps the cone
  as constraints (:func:`cone_constraints`).
- :class:`SmoothConeForces` (m = 3, least_squares' default): an unconstrained, smooth map onto the
  *open* cone, f = s(α)·(n + μ·(β t1 + γ t2)/√(1 + β² + γ²)) with s = softplus(α) > 0 N. Exact cone,
  no bounds; a force *on* the cone's surface (friction saturated) or at zero is reached only
  asymptotically (|β, γ| → ∞ or α → −∞), so such an answer is approached to the solver's tolerance.
- :class:`PyramidForces` (m = sides): non-negative weights of the edges of the regular pyramid
  *inscribed* in the cone, g_j = n + μ cos(π/m)(cos(2πj/m) t1 + sin(2πj/m) t2), bounds w ≥ 0. Linear,
  but it loses the slivers between pyramid and cone (up to 1 − cos(π/m) of the tangential range, 7.6 %
  for m = 8), and least_squares' bounded TRF converges poorly when many weights sit on their bound
  (docs/notes.md, "Fit (issue 21)"), so it is offered, not the default.

least_squares' default is neither: ComponentForces plus the exterior penalty of
:mod:`forceopt.fit.costs.cone_penalty`, whose normals follow the simulated rotations.

The normals are taken at a *reference* trajectory (finger k's world normal at frame t is R_t n_k,
R_t the reference rotation at the start of frame t); the fit re-linearises at the solution's
trajectory until the rotations stop changing (see :mod:`forceopt.fit.stages.solve`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from forceopt.errors import ForceoptError, check_shape
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.wrench import contact_frames


def world_normals(quats: np.ndarray, normals_obj: np.ndarray) -> np.ndarray:
    """(T, K, 3) world normals ``R(q_t) n_k`` from (T, 4) XYZW orientations and (K, 3) object normals."""
    R = unitquat_to_rotmat(np.asarray(quats, float))
    return np.einsum("tij,kj->tki", R, normals_obj)


def tangent_basis(normals_obj: np.ndarray) -> np.ndarray:
    """(K, 3, 2) object-frame tangent directions (t1, t2) at contacts with (K, 3) unit normals."""
    return contact_frames(normals_obj)[..., 1:]


def cone_constraints(forces, normals: np.ndarray, mu: float):
    """Smooth cone constraints, all ≥ 0 when satisfied.

    Args:
        forces: (N, 3) world, N, numpy; or a CasADi column (3N,) of the same forces row-major.
        normals: (N, 3) world unit normals (numeric).
    Returns:
        (normal (N,), cone (N,)): ``n·f`` and ``μ²(n·f)² − ‖f_t‖²``; together ≥ 0 ⇔ inside the cone.
        For CasADi input, two CasADi columns.
    """
    check_shape("normals", normals, (None, 3))
    if isinstance(forces, np.ndarray):
        fn = np.einsum("ni,ni->n", forces, normals)
        ft2 = np.einsum("ni,ni->n", forces, forces) - fn**2
        return fn, mu**2 * fn**2 - ft2
    import casadi as ca

    F = ca.reshape(forces, 3, normals.shape[0])  # column i = force i (CasADi is column-major)
    fn = ca.sum1(ca.DM(normals.T) * F).T
    ft2 = ca.sum1(F * F).T - fn**2
    return fn, mu**2 * fn**2 - ft2


class _ForceParam:
    """Common shape handling: ``normals`` (T−1, K, 3) world, unit; ``mu`` ≥ 0."""

    n_vars: int
    nonnegative: bool = False

    def __init__(self, normals: np.ndarray, mu: float):
        check_shape("normals", normals, (None, None, 3))
        if not mu >= 0:
            raise ForceoptError(f"mu: must be >= 0, got {mu}")
        self.normals = np.asarray(normals, float)
        self.mu = float(mu)
        self.frames = contact_frames(self.normals)  # (T−1, K, 3, 3) columns n, t1, t2

    def forces(self, w: np.ndarray) -> np.ndarray:
        """(T−1, K, 3) world forces, N, from (T−1, K, m) variables."""
        raise NotImplementedError

    def d_forces(self, w: np.ndarray) -> np.ndarray:
        """(T−1, K, 3, m) Jacobian of each finger's force w.r.t. its own m variables."""
        raise NotImplementedError

    def from_forces(self, forces: np.ndarray) -> np.ndarray:
        """(T−1, K, m) variables whose forces are (close to) ``forces`` (T−1, K, 3)."""
        raise NotImplementedError


class ComponentForces(_ForceParam):
    n_vars = 3

    def forces(self, w):
        return np.asarray(w, float).copy()

    def d_forces(self, w):
        return np.broadcast_to(np.eye(3), w.shape[:2] + (3, 3)).copy()

    def from_forces(self, forces):
        return np.asarray(forces, float).copy()


class PyramidForces(_ForceParam):
    nonnegative = True

    def __init__(self, normals: np.ndarray, mu: float, sides: int = 8):
        super().__init__(normals, mu)
        if sides < 3:
            raise ForceoptError(f"pyramid sides: must be >= 3, got {sides}")
        self.n_vars = int(sides)
        n, t1, t2 = self.frames[..., 0], self.frames[..., 1], self.frames[..., 2]
        mu_in = self.mu * np.cos(np.pi / sides)
        ang = 2 * np.pi * np.arange(sides) / sides
        self.edges = n[..., None] + mu_in * (t1[..., None] * np.cos(ang) + t2[..., None] * np.sin(ang))

    def forces(self, w):
        return np.einsum("tkim,tkm->tki", self.edges, w)

    def d_forces(self, w):
        return self.edges.copy()

    def from_forces(self, forces):
        T1, K = forces.shape[:2]
        w = np.zeros((T1, K, self.n_vars))
        for t in range(T1):
            for k in range(K):  # non-negative least squares: the closest force inside the pyramid
                w[t, k] = nnls(self.edges[t, k], forces[t, k])[0]
        return w


class SmoothConeForces(_ForceParam):
    n_vars = 3
    # Smallest normal force an initial value is given, N (softplus⁻¹ of 0 is −∞).
    MIN_NORMAL = 1e-3
    # Initial values keep their tangential part below this fraction of the friction limit.
    MAX_FRICTION_FRACTION = 0.999

    def _parts(self, w):
        alpha, u = w[..., 0], w[..., 1:]
        s = np.logaddexp(0.0, alpha)  # softplus, overflow-safe
        d = np.sqrt(1.0 + np.einsum("...i,...i->...", u, u))
        tau = self.mu * u / d[..., None]
        return alpha, u, s, d, tau

    def forces(self, w):
        _, _, s, _, tau = self._parts(np.asarray(w, float))
        local = np.concatenate([np.ones_like(s)[..., None], tau], -1) * s[..., None]
        return np.einsum("tkij,tkj->tki", self.frames, local)

    def d_forces(self, w):
        alpha, u, s, d, tau = self._parts(np.asarray(w, float))
        sig = 0.5 * (1.0 + np.tanh(0.5 * alpha))  # d softplus / dα, overflow-safe
        d_local = np.zeros(w.shape[:2] + (3, 3))
        d_local[..., 0, 0] = sig
        d_local[..., 1:, 0] = sig[..., None] * tau
        eye = np.eye(2)
        dtau = self.mu * (eye / d[..., None, None] - np.einsum("...i,...j->...ij", u, u) / d[..., None, None] ** 3)
        d_local[..., 1:, 1:] = s[..., None, None] * dtau
        return np.einsum("tkij,tkjm->tkim", self.frames, d_local)

    def from_forces(self, forces):
        local = np.einsum("tkji,tkj->tki", self.frames, np.asarray(forces, float))  # (n, t1, t2) coords
        a = np.maximum(local[..., 0], self.MIN_NORMAL)
        tau = local[..., 1:] / a[..., None]
        r = np.linalg.norm(tau, axis=-1) / max(self.mu, 1e-12)
        r_c = np.minimum(r, self.MAX_FRICTION_FRACTION)
        scale = np.where(r > 0, r_c / np.maximum(r, 1e-300), 0.0)
        rho = (tau / max(self.mu, 1e-12)) * scale[..., None]  # |rho| < 1
        u = rho / np.sqrt(1.0 - np.einsum("...i,...i->...", rho, rho))[..., None]
        alpha = a + np.log(-np.expm1(-a))  # softplus⁻¹(a) = log(eᵃ − 1), stable for large a
        return np.concatenate([alpha[..., None], u], -1)
