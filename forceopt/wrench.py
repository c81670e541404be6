"""Net wrench <-> fingertip forces: the grasp map and the friction-cone distribution (an SOCP).

Conventions (DESIGN.md §3, §7):
    forces:     (..., K, 3) world frame, N, one per contact.
    lever_arms: (..., K, 3) world frame, m — contact position minus COM, i.e. ``R @ c_i``.
    normals:    (..., K, 3) world frame, unit, pointing INTO the object (a pushing finger has n·f > 0).
    wrench:     (..., 6) world frame ``[F (N); τ (N·m) about the COM]``.

The grasp map G (6, 3K) sends stacked forces to the wrench they exert: ``w = G @ f.reshape(-1)``.
Motion fixes only w; the (3K − 6)-dimensional null space of G holds the internal "squeeze" forces,
which the distribution below fixes by a prior: minimum force norm, plus an optional target normal force
per finger (the grip). Every finger must push (n·f ≥ min_normal) and stay in its Coulomb cone
‖f − (n·f) n‖ ≤ μ n·f.

The problem is posed in local contact frames (n, t1, t2): f_i = a_i n_i + b_i t1_i + c_i t2_i. The cones
are then ‖(b_i, c_i)‖ ≤ μ a_i, independent of the data, so a single-frame problem is DPP-compiled once
(:class:`WrenchDistributor`) and many frames stack into one sparse problem (:func:`distribute_wrench`).
Both are solved with CLARABEL. The wrench is first imposed as an equality; if that is infeasible (no
cone-respecting forces reproduce it), an exact-penalty problem minimises the wrench residual instead and
the solution reports which frames are reproduced and the residual of the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from forceopt.errors import ForceoptError, check_finite, check_shape
from forceopt.geometry.kinematics import skew

SOLVER = "CLARABEL"


@dataclass(frozen=True)
class WrenchSolution:
    """Result of a wrench distribution over T frames and K contacts.

    Attributes:
        forces: (T, K, 3) world frame, N; every finger pushes and lies in its cone (to solver tolerance).
        residual: (T, 6) ``wrench − G f`` [N; N·m]; ~0 where the wrench was reproducible.
        exact: (T,) bool, residual within tolerance (``atol·(1 + ‖w_t‖)``).
        status: "optimal" (equality held in every frame) or "soft" (the penalty fallback was needed).
        solve_time_s: wall time spent in cvxpy/CLARABEL, s.
    """

    forces: np.ndarray
    residual: np.ndarray
    exact: np.ndarray
    status: str
    solve_time_s: float

    @property
    def feasible(self) -> bool:
        """True when every frame's wrench is reproduced."""
        return bool(self.exact.all())


# ---------------------------------------------------------------------------------- grasp map, cones


def grasp_matrix(lever_arms: np.ndarray) -> np.ndarray:
    """Grasp map: (..., K, 3) world lever arms, m -> (..., 6, 3K), ``[F; τ] = G @ f.reshape(..., 3K)``."""
    r = np.asarray(lever_arms, float)
    check_shape("lever_arms", r, (..., None, 3))
    eye = np.broadcast_to(np.eye(3), r.shape[:-1] + (3, 3))
    blocks = np.concatenate([eye, skew(r)], axis=-2)  # (..., K, 6, 3)
    return np.concatenate(np.moveaxis(blocks, -3, 0), axis=-1)


def contact_forces_to_wrench(forces: np.ndarray, lever_arms: np.ndarray) -> np.ndarray:
    """(..., K, 3) forces N and lever arms m, world -> (..., 6) net wrench [ΣF; Σ r × F] about the COM."""
    f = np.asarray(forces, float)
    r = np.asarray(lever_arms, float)
    return np.concatenate([f.sum(-2), np.cross(r, f).sum(-2)], axis=-1)


def contact_frames(normals: np.ndarray) -> np.ndarray:
    """(..., K, 3) unit normals -> (..., K, 3, 3) right-handed orthonormal frames, columns (n, t1, t2)."""
    n = np.asarray(normals, float)
    # Seed the tangent with the world axis least aligned with n, so the cross product never degenerates.
    axis = np.eye(3)[np.argmin(np.abs(n), axis=-1)]
    t1 = np.cross(n, axis)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([n, t1, t2], axis=-1)


def normal_and_tangential(forces: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split (..., K, 3) forces: normal component n·f (..., K), N, and tangential norm (..., K), N."""
    f = np.asarray(forces, float)
    n = np.asarray(normals, float)
    fn = np.einsum("...i,...i->...", f, n)
    ft = np.linalg.norm(f - fn[..., None] * n, axis=-1)
    return fn, ft


def friction_cone_margin(forces: np.ndarray, normals: np.ndarray, mu: float) -> np.ndarray:
    """(..., K) μ·(n·f) − ‖f_t‖, N: ≥ 0 inside the cone (and then n·f ≥ 0, the finger pushes)."""
    fn, ft = normal_and_tangential(forces, normals)
    return mu * fn - ft


def _unit_normals(normals: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(normals, axis=-1, keepdims=True)
    if (nrm < 1e-9).any():
        raise ForceoptError("normals: contains a zero vector")
    return normals / nrm


# ---------------------------------------------------------------------------------- the SOCP
def _local_grasp_blocks(lever_arms: np.ndarray, frames: np.ndarray, length: float) -> np.ndarray:
    """(T, 6, 3K) grasp maps acting on local (a, b, c) coordinates; torque rows divided by ``length`` so
    newtons and newton-metres weigh alike in the solver and in the residual penalty."""
    T, K = lever_arms.shape[:2]
    G = grasp_matrix(lever_arms)  # (T, 6, 3K)
    E = np.zeros((T, 3 * K, 3 * K))
    for k in range(K):
        E[:, 3 * k:3 * k + 3, 3 * k:3 * k + 3] = frames[:, k]
    A = G @ E
    A[:, 3:] /= length
    return A


def _problem(A, w, grip, grip_weight, n_rows: int, K: int, mu: float, min_normal: float,
             soft_penalty=None, reference=None):
    """The SOCP over local coordinates x (n_rows·K, 3). ``A`` maps vec(x) to the scaled wrench ``w``.
    With ``soft_penalty`` the equality becomes a slack paid for by ρ·Σ_t ‖s_t‖₂ (an exact penalty: for
    ρ above the multipliers the slack is zero wherever the equality is feasible). ``reference``
    (n_rows·K, 3) local coordinates: the norm term measures the distance to it instead of to zero."""
    x = cp.Variable((n_rows * K, 3))
    a = x[:, 0]
    cons = [a >= min_normal, cp.SOC(mu * a, x[:, 1:], axis=1)]
    obj = cp.sum_squares(x if reference is None else x - reference)
    if grip is not None:
        obj = obj + grip_weight * cp.sum_squares(a - grip)
    lhs = A @ cp.reshape(x, (n_rows * K * 3,), order="C")
    if soft_penalty is None:
        cons.append(lhs == w)
    else:
        s = cp.reshape(lhs - w, (n_rows, 6), order="C")
        obj = obj + soft_penalty * cp.sum(cp.norm(s, 2, axis=1))
    return cp.Problem(cp.Minimize(obj), cons), x


def _solve(prob: cp.Problem) -> str:
    try:
        # warm_start=False: cvxpy would otherwise reuse the previous CLARABEL solve, making the result
        # depend on the history of solves (~1e-7 N), so output would depend on job scheduling
        prob.solve(solver=SOLVER, warm_start=False)
    except cp.error.SolverError as e:  # numerical breakdown: let the caller fall back
        return f"solver_error: {e}".splitlines()[0]
    return prob.status


def _check_inputs(wrench, lever_arms, normals, grip, mu, min_normal):
    w = np.asarray(wrench, float)
    r = np.asarray(lever_arms, float)
    n = np.asarray(normals, float)
    check_shape("wrench", w, (None, 6))
    T = w.shape[0]
    check_shape("lever_arms", r, (T, None, 3))
    K = r.shape[1]
    check_shape("normals", n, (T, K, 3))
    for name, arr in (("wrench", w), ("lever_arms", r), ("normals", n)):
        check_finite(name, arr)
    g = None
    if grip is not None:
        g = np.asarray(grip, float)
        check_shape("grip", g, (T, K))
        check_finite("grip", g)
    if not (np.isfinite(mu) and mu > 0):
        raise ForceoptError(f"mu: friction coefficient must be positive, got {mu}")
    if not (np.isfinite(min_normal) and min_normal >= 0):
        raise ForceoptError(f"min_normal: must be a non-negative force in N, got {min_normal}")
    return w, r, _unit_normals(n), g


def distribute_wrench(wrench, lever_arms, normals, mu: float = 0.8, min_normal: float = 0.0,
                      grip=None, grip_weight: float = 10.0, penalty: float = 1e3,
                      atol: float = 1e-6, reference=None) -> WrenchSolution:
    """Fingertip forces that exert a given net wrench, every finger pushing inside its friction cone.

    All T frames form one sparse SOCP (frames are independent, so this equals T separate solves):
        minimise   Σ ‖f_tk − f⁰_tk‖² + grip_weight · Σ (n_tk·f_tk − grip_tk)²
        subject to G_t f_t = w_t,  n_tk·f_tk ≥ min_normal,  ‖f_tk − (n·f) n‖ ≤ μ n_tk·f_tk.
    If the equality is infeasible, the equality is replaced by ``penalty·(1 + max‖w‖)·Σ_t ‖w_t − G_t f_t‖``
    (torque rows scaled by the grasp size) and ``status == "soft"``.

    Args:
        wrench: (T, 6) world [F (N); τ about the COM (N·m)].
        lever_arms: (T, K, 3) world contact positions relative to the COM, m.
        normals: (T, K, 3) world inward normals (normalised here).
        mu: Coulomb friction coefficient (> 0).
        min_normal: smallest normal force each finger applies, N (≥ 0).
        grip: (T, K) target normal force per finger, N (the internal squeeze), or None.
        reference: (T, K, 3) world forces f⁰, N, or None (f⁰ = 0: the minimum-norm split). With the
            wrench of ``reference`` itself this is the split nearest to it inside the cones: a split
            moved into its cones without changing what it does to the object.
        grip_weight: weight of the grip tracking term relative to the force norm; the default 10 makes
            the normal forces follow the grip closely (the norm term still shares out what the
            wrench needs beyond it).
        penalty: exact-penalty factor of the soft fallback.
        atol: relative tolerance defining ``WrenchSolution.exact``.
    Returns:
        WrenchSolution with forces (T, K, 3) world frame, N.
    """
    w, r, n, g = _check_inputs(wrench, lever_arms, normals, grip, mu, min_normal)
    T, K = r.shape[:2]
    length = max(float(np.linalg.norm(r, axis=-1).max()), 1e-3)
    frames = contact_frames(n)
    A = sp.block_diag(list(_local_grasp_blocks(r, frames, length)), format="csr")
    w_scaled = w.copy()
    w_scaled[:, 3:] /= length
    w_vec = w_scaled.reshape(-1)
    g_vec = None if g is None else g.reshape(-1)
    ref = None
    if reference is not None:
        f0 = np.asarray(reference, float)
        check_shape("reference", f0, (T, K, 3))
        check_finite("reference", f0)
        ref = np.einsum("tkji,tkj->tki", frames, f0).reshape(T * K, 3)  # local (n, t1, t2) coordinates

    t0 = time.perf_counter()
    prob, x = _problem(A, w_vec, g_vec, grip_weight, T, K, mu, min_normal, reference=ref)
    status = _solve(prob)
    if status not in ("optimal", "optimal_inaccurate"):
        rho = penalty * (1.0 + float(np.abs(w_scaled).max()))
        prob, x = _problem(A, w_vec, g_vec, grip_weight, T, K, mu, min_normal, soft_penalty=rho, reference=ref)
        soft_status = _solve(prob)
        if soft_status not in ("optimal", "optimal_inaccurate"):
            raise ForceoptError(f"wrench distribution: solver failed ({status}; fallback {soft_status})")
        status = "soft"
    else:
        status = "optimal"
    elapsed = time.perf_counter() - t0
    return _solution(x.value.reshape(T, K, 3), frames, r, w, status, elapsed, atol)


def _solution(local, frames, r, w, status, elapsed, atol) -> WrenchSolution:
    forces = np.einsum("tkij,tkj->tki", frames, local)
    residual = w - contact_forces_to_wrench(forces, r)
    exact = np.linalg.norm(residual, axis=1) <= atol * (1.0 + np.linalg.norm(w, axis=1))
    return WrenchSolution(forces, residual, exact, status, elapsed)


class WrenchDistributor:
    """The single-frame distribution compiled once (cvxpy DPP Parameters) and re-solved per frame:
    the fast path for closed loops that need one frame at a time (e.g. inverse dynamics). Same problem
    and fallback as :func:`distribute_wrench` with T = 1.

    Args:
        n_contacts: K.
        mu, min_normal, grip_weight, penalty, atol: as in :func:`distribute_wrench`.
    """

    def __init__(self, n_contacts: int = 5, mu: float = 0.8, min_normal: float = 0.0,
                 grip_weight: float = 10.0, penalty: float = 1e3, atol: float = 1e-6):
        _check_inputs(np.zeros((1, 6)), np.zeros((1, n_contacts, 3)), np.ones((1, n_contacts, 3)),
                      None, mu, min_normal)
        self.K, self.mu, self.min_normal, self.penalty, self.atol = n_contacts, mu, min_normal, penalty, atol
        K = n_contacts
        self._A = cp.Parameter((6, 3 * K))
        self._w = cp.Parameter(6)
        # DPP needs parameter × parameter-free products only: the grip term is written as
        # ‖√w·a − √w·grip‖² and the soft residual goes through a slack variable.
        self._sqrt_gw = cp.Parameter(nonneg=True)
        self._grip_scaled = cp.Parameter(K)
        self._rho = cp.Parameter(nonneg=True)
        self._grip_weight = grip_weight
        self._hard, self._x_hard = self._build(None)
        self._soft, self._x_soft = self._build(self._rho)

    def _build(self, rho):
        x = cp.Variable((self.K, 3))
        a = x[:, 0]
        cons = [a >= self.min_normal, cp.SOC(self.mu * a, x[:, 1:], axis=1)]
        obj = cp.sum_squares(x) + cp.sum_squares(self._sqrt_gw * a - self._grip_scaled)
        lhs = self._A @ cp.reshape(x, (3 * self.K,), order="C")
        if rho is None:
            cons.append(lhs == self._w)
        else:
            slack = cp.Variable(6)
            cons.append(lhs - self._w == slack)
            obj = obj + rho * cp.norm(slack, 2)
        return cp.Problem(cp.Minimize(obj), cons), x

    def solve(self, wrench, lever_arms, normals, grip=None) -> WrenchSolution:
        """wrench (6,) world [N; N·m], lever_arms (K, 3) world m, normals (K, 3) inward, grip (K,) N or
        None -> WrenchSolution with T = 1."""
        g = None if grip is None else np.asarray(grip, float)[None]
        w, r, n, g = _check_inputs(np.asarray(wrench, float)[None], np.asarray(lever_arms, float)[None],
                                   np.asarray(normals, float)[None], g, self.mu, self.min_normal)
        length = max(float(np.linalg.norm(r, axis=-1).max()), 1e-3)
        frames = contact_frames(n)
        self._A.value = _local_grasp_blocks(r, frames, length)[0]
        ws = w[0].copy()
        ws[3:] /= length
        self._w.value = ws
        sqrt_gw = 0.0 if g is None else float(np.sqrt(self._grip_weight))
        self._sqrt_gw.value = sqrt_gw
        self._grip_scaled.value = np.zeros(self.K) if g is None else sqrt_gw * g[0]
        t0 = time.perf_counter()
        status, x = _solve(self._hard), self._x_hard
        if status in ("optimal", "optimal_inaccurate"):
            status = "optimal"
        else:
            self._rho.value = self.penalty * (1.0 + float(np.abs(ws).max()))
            soft_status, x = _solve(self._soft), self._x_soft
            if soft_status not in ("optimal", "optimal_inaccurate"):
                raise ForceoptError(f"wrench distribution: solver failed ({status}; fallback {soft_status})")
            status = "soft"
        elapsed = time.perf_counter() - t0
        return _solution(x.value[None], frames, r, w, status, elapsed, self.atol)


def project_to_cone(forces: np.ndarray, normals: np.ndarray, mu: float, min_normal: float = 0.0,
                    shrink: float = 1e-9) -> np.ndarray:
    """Snap forces onto the admissible set: normal component raised to ``min_normal`` if below it,
    tangential part scaled to at most ``(1 − shrink)·μ·(n·f)``. Interior-point solutions sit on the
    cone boundary only to ~1e-9; this makes "pushes and lies in its cone" hold exactly in floating
    point, at the cost of a change of the same ~1e-9 N.

    forces (..., K, 3) N and unit normals (..., K, 3), world frame -> (..., K, 3) N.
    """
    f = np.asarray(forces, float)
    n = np.asarray(normals, float)
    fn = np.maximum(np.einsum("...i,...i->...", f, n), min_normal)
    ft = f - np.einsum("...i,...i->...", f, n)[..., None] * n
    ft_norm = np.linalg.norm(ft, axis=-1)
    limit = (1.0 - shrink) * mu * fn
    scale = np.where(ft_norm > limit, limit / np.maximum(ft_norm, 1e-300), 1.0)
    return fn[..., None] * n + scale[..., None] * ft
