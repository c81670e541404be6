"""Bullet's free-body integrator, the pieces every replica shares: its constants, copied so rounding
matches (DESIGN.md §4), and a float64 numpy forward of one substep.

The torch, CasADi and numpy versions of the substep all read the constants from here; the numpy
forward is what the PyBullet backend's vectorised frame path predicts orientations with
(:func:`frame_orientations`).

Substep (row vectors (B, n), R (B, 3, 3) from q; the formulas of :mod:`forceopt.sim.torch_backend`):
  vec R = vec(q qᵀ) M;  ω_B = Rᵀω;  g = ω_B × Iω_B;  α_B = I⁻¹(A·vec R − g);  α = R α_B
  v⁻ = v + (a − c(1+|v|)v) dt;  ω⁻ = ω + (α − c(1+|ω|)ω) dt;  v', ω' = clamp(v⁻, ω⁻, ±100)
  p' = p + v' dt;  dq = [ω' s(|ω'|²), h(|ω'|²)];  u = dq ⊗ q;  q' = u / |u|
with a = ΣF/m + g the frame's linear acceleration and A (3, 9) its body-torque matrix (both zero-
force/gravity-only on the substeps of an impulse frame that carry no force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from forceopt.sim.base import VELOCITY_CLAMP

# Bullet's small-angle switch of the quaternion update (|ω| below it: Taylor expansion) and its
# Taylor coefficient (≈ 1/48), as Bullet writes them.
SMALL_ANGLE = 0.001
TAYLOR_C = 0.020833333333
# Bullet's ANGULAR_MOTION_THRESHOLD (½·SIMD_HALF_PI = π/4): btMultiBody::integrateTransforms sets
# |ω| to π/(4·dt) in the half-angle formula when |ω|·dt exceeds it (ω itself is kept, so dq is not unit
# and the normalisation after the product sets the turn). Measured: replicated, PyBullet agrees to 1e-16.
ANGULAR_LIMIT = 0.5 * (0.5 * math.pi)

__all__ = ["ANGULAR_LIMIT", "SMALL_ANGLE", "TAYLOR_C", "VELOCITY_CLAMP", "StepConsts", "forward_substep",
           "frame_orientations"]


@dataclass(frozen=True, eq=False)
class StepConsts:
    """Constants of one rollout (float64 numpy arrays).

    Attributes:
        inertia, inertia_inv: (B, 3, 3) body-frame inertia about the COM and its inverse, per sample.
        rot_map: (16, 9) vec(q qᵀ) -> vec R.  qmul_map: (16, 4) vec(a bᵀ) -> a ⊗ b.
        gravity: (B, 3) m/s² (the acceleration of substeps that carry no force).
        dt: substep, s.  substeps / force_substeps: per frame.  damping: Bullet's c (0 = off).
    """

    inertia: np.ndarray
    inertia_inv: np.ndarray
    rot_map: np.ndarray
    qmul_map: np.ndarray
    gravity: np.ndarray
    dt: float
    substeps: int
    force_substeps: int
    damping: float


# numpy: at this size an op is overhead-bound, and a numpy elementwise op or small matmul costs
# ~5-10x less than torch's dispatcher (np.cross/np.sum are avoided: slow at this size).
_I1, _I2 = [1, 2, 0], [2, 0, 1]


def _cross(a, b):
    """Row-wise a × b of (B, 3) arrays."""
    return a[:, _I1] * b[:, _I2] - a[:, _I2] * b[:, _I1]


def _dot(a, b):
    """Row-wise ⟨a, b⟩ (B, 1) of (B, n) arrays."""
    return np.einsum("ij,ij->i", a, b)[:, None]


def _row_mat(a, m):
    """(B, n) rows times (B, n, k) matrices -> (B, k)."""
    return np.matmul(a[:, None, :], m)[:, 0]


def _mat_col(m, a):
    """(B, k, n) matrices times (B, n) columns -> (B, k)."""
    return np.matmul(m, a[:, :, None])[:, :, 0]


def forward_substep(p, q, v, w, acc, amat, k: StepConsts):
    """One substep of (B, n) float64 rows -> the new (p, q, v, w). ``acc`` (B, 3) the linear
    acceleration, m/s²; ``amat`` (B, 3, 9) the body-torque matrix, or None: no force (gravity in ``acc``)."""
    dt, c, bsz = k.dt, k.damping, q.shape[0]
    vec_r = (q[:, :, None] * q[:, None, :]).reshape(bsz, 16) @ k.rot_map
    rot = vec_r.reshape(bsz, 3, 3)
    w_b = _row_mat(w, rot)  # Rᵀω
    iw_b = _mat_col(k.inertia, w_b)  # I ω_B
    rhs = -_cross(w_b, iw_b)
    if amat is not None:
        rhs = rhs + _mat_col(amat, vec_r)
    alpha_b = _mat_col(k.inertia_inv, rhs)
    alpha = _mat_col(rot, alpha_b)
    if c:
        nv = np.sqrt(_dot(v, v))
        nw = np.sqrt(_dot(w, w))
        acc = acc - c * (1 + nv) * v
        alpha = alpha - c * (1 + nw) * w
    v_pre, w_pre = v + acc * dt, w + alpha * dt
    v1 = np.minimum(np.maximum(v_pre, -VELOCITY_CLAMP), VELOCITY_CLAMP)
    w1 = np.minimum(np.maximum(w_pre, -VELOCITY_CLAMP), VELOCITY_CLAMP)
    p1 = p + v1 * dt
    ww = _dot(w1, w1)
    small = ww < SMALL_ANGLE ** 2
    angle = np.sqrt(np.where(small, 1.0, ww))
    limited = ~small & (angle * dt > ANGULAR_LIMIT)
    angle = np.where(limited, ANGULAR_LIMIT / dt, angle)
    half = (0.5 * dt) * angle
    sn, cs = np.sin(half), np.cos(half)
    sinc = np.where(small, 0.5 * dt - (dt * dt * dt) * TAYLOR_C * ww, sn / angle)
    ch = np.where(small, 1.0 - (0.125 * dt * dt) * ww, cs)
    dq = np.concatenate([w1 * sinc, ch], axis=1)
    u = (dq[:, :, None] * q[:, None, :]).reshape(bsz, 16) @ k.qmul_map
    nu = np.sqrt(_dot(u, u))
    q1 = u / nu
    return p1, q1, v1, w1


def frame_orientations(state0: np.ndarray, acc: np.ndarray, amat: np.ndarray, k: StepConsts) -> np.ndarray:
    """The replica's orientation at the start of every substep of one frame and at its end (what
    the PyBullet backend aims its per-substep torques with).

    Args:
        state0: (B, 13) frame-start states, unit q.  acc: (B, 3) the frame's linear acceleration
            ΣF/m + g.  amat: (B, 3, 9) its body-torque matrix.  k: the constants (B-row arrays).
    Returns:
        (n + 1, B, 4) XYZW quaternions, n = ``k.substeps`` (row 0 is state0's q).
    """
    p, q, v, w = state0[:, 0:3], state0[:, 3:7], state0[:, 7:10], state0[:, 10:13]
    out = np.empty((k.substeps + 1,) + q.shape)
    out[0] = q
    for s in range(k.substeps):
        forced = s < k.force_substeps
        p, q, v, w = forward_substep(p, q, v, w, acc if forced else k.gravity, amat if forced else None, k)
        out[s + 1] = q
    return out
