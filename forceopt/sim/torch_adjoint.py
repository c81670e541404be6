"""The torch backend's rollout as one ``torch.autograd.Function`` with a hand-written backward (adjoint).

Why hand-written: a 10-frame clip is 80 substeps of ~30 tiny batched ops each; plain autograd
records ~2,500 graph nodes and its per-node overhead, not arithmetic, dominates at B = 64. Here the
forward runs without a graph in float64 numpy (whose per-call cost at this size is several times
below torch's dispatcher), saves each substep's intermediates, and the backward walks the substeps
in reverse with the closed-form vector-Jacobian products below. Measured at B = 64 on one core:
~2-3× faster forward + backward than plain autograd. Inputs on another device are copied to the
CPU and the results back.
``TorchSimulator(backward="autograd")`` keeps the plain-autograd path; tests compare the two and
run ``torch.autograd.gradcheck`` on this one. Double backward is not supported.

Substep (row vectors (B, n), R (B, 3, 3) from q; same formulas as :mod:`forceopt.sim.torch_backend`):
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
import torch

from forceopt.sim.params import VELOCITY_CLAMP

# Bullet's small-angle switch of the quaternion update and its Taylor coefficient (≈ 1/48), copied
# so rounding matches; shared with the autograd path in forceopt.sim.torch_backend.
_SMALL_ANGLE = 0.001
_TAYLOR_C = 0.020833333333
# Bullet's ANGULAR_MOTION_THRESHOLD (½·SIMD_HALF_PI = π/4): btMultiBody::integrateTransforms sets
# |ω| to π/(4·dt) in the half-angle formula when |ω|·dt exceeds it (ω itself is kept, so dq is not unit
# and the normalisation after the product sets the turn). Measured: replicated, PyBullet agrees to 1e-16.
_ANGULAR_LIMIT = 0.5 * (0.5 * math.pi)


@dataclass(frozen=True, eq=False)
class AdjointConsts:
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


# numpy, not torch, for the tape: at B = 64 an op is overhead-bound, and a numpy elementwise op or
# small matmul costs ~5-10x less than torch's dispatcher (np.cross/np.sum are avoided: slow at this size).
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


def _forward_substep(p, q, v, w, acc, amat, k: AdjointConsts):
    """One substep; returns the new (p, q, v, w) and what the backward needs."""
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
    nv = nw = None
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
    small = ww < _SMALL_ANGLE ** 2
    angle = np.sqrt(np.where(small, 1.0, ww))
    limited = ~small & (angle * dt > _ANGULAR_LIMIT)
    angle = np.where(limited, _ANGULAR_LIMIT / dt, angle)
    half = (0.5 * dt) * angle
    sn, cs = np.sin(half), np.cos(half)
    sinc = np.where(small, 0.5 * dt - (dt * dt * dt) * _TAYLOR_C * ww, sn / angle)
    ch = np.where(small, 1.0 - (0.125 * dt * dt) * ww, cs)
    dq = np.concatenate([w1 * sinc, ch], axis=1)
    u = (dq[:, :, None] * q[:, None, :]).reshape(bsz, 16) @ k.qmul_map
    nu = np.sqrt(_dot(u, u))
    q1 = u / nu
    saved = (q, vec_r, w, w_b, iw_b, alpha_b, v, nv, nw, v_pre, w_pre, w1, small, limited, angle, sn, cs,
             sinc, dq, nu, q1, amat)
    return (p1, q1, v1, w1), saved


def frame_orientations(state0: np.ndarray, acc: np.ndarray, amat: np.ndarray, k: AdjointConsts) -> np.ndarray:
    """The replica's orientation at the start of every substep of one frame and at its end, with no
    tape (what the PyBullet backend aims its per-substep torques with).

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
        (p, q, v, w), _ = _forward_substep(p, q, v, w, acc if forced else k.gravity,
                                           amat if forced else None, k)
        out[s + 1] = q
    return out


def _backward_substep(gp, gq1, gv1, gw1, saved, k: AdjointConsts):
    """Vector-Jacobian product of one substep: grads of (p', q', v', ω') -> grads of (p, q, v, ω),
    of the frame's acceleration a (B, 3) and of its torque matrix A (B, 3, 9) (None if unforced)."""
    (q, vec_r, w, w_b, iw_b, alpha_b, v, nv, nw, v_pre, w_pre, w1, small, limited, angle, sn, cs,
     sinc, dq, nu, q1, amat) = saved
    dt, c, bsz = k.dt, k.damping, q.shape[0]
    rot = vec_r.reshape(bsz, 3, 3)
    gv1 = gv1 + gp * dt
    # q' = u/|u|
    gu = (gq1 - q1 * _dot(q1, gq1)) / nu
    # u = vec(dq qᵀ) T  ->  G_ij = Σ_k T[ij, k] gu_k
    gmat = (gu @ k.qmul_map.T).reshape(bsz, 4, 4)
    gdq = _mat_col(gmat, q)
    gq = _row_mat(dq, gmat)
    # dq = [ω' s, h] with s, h functions of |ω'|²
    gw1 = gw1 + gdq[:, :3] * sinc
    gs = _dot(gdq[:, :3], w1)
    gh = gdq[:, 3:]
    inv2a = 0.5 / angle
    ds = np.where(small, -(dt * dt * dt) * _TAYLOR_C, (0.5 * dt * cs * angle - sn) / (angle * angle) * inv2a)
    dh = np.where(small, -0.125 * dt * dt, -sn * (0.5 * dt) * inv2a)
    ds, dh = np.where(limited, 0.0, ds), np.where(limited, 0.0, dh)  # s, h constant past the limit
    gw1 = gw1 + (2.0 * (gs * ds + gh * dh)) * w1
    # clamp (gradient passes where the bound is not exceeded, as torch.clamp's)
    gv_pre = gv1 * (np.abs(v_pre) <= VELOCITY_CLAMP)
    gw_pre = gw1 * (np.abs(w_pre) <= VELOCITY_CLAMP)
    gacc, galpha = gv_pre * dt, gw_pre * dt
    gv, gw = gv_pre, gw_pre
    if c:
        # d[(1+|x|)x]/dx = (1+|x|) I + x xᵀ/|x|  (0 at x = 0)
        gv = gv - c * ((1 + nv) * gacc + v * (_dot(v, gacc) / np.maximum(nv, 1e-300)))
        gw = gw - c * ((1 + nw) * galpha + w * (_dot(w, galpha) / np.maximum(nw, 1e-300)))
    # α = R α_B
    galpha_b = _row_mat(galpha, rot)
    grot = galpha[:, :, None] * alpha_b[:, None, :]
    grhs = _row_mat(galpha_b, k.inertia_inv)
    gamat = None
    # rhs ∋ −(ω_B × Iω_B):  (a×b)·g = a·(b×g) = b·(g×a)
    gw_b = _cross(grhs, iw_b) + _row_mat(_cross(w_b, grhs), k.inertia)
    # ω_B = Rᵀω
    gw = gw + _mat_col(rot, gw_b)
    grot = grot + w[:, :, None] * gw_b[:, None, :]
    gvec = grot.reshape(bsz, 9)
    if amat is not None:
        gamat = grhs[:, :, None] * vec_r[:, None, :]
        gvec = gvec + _row_mat(grhs, amat)
    gqq = (gvec @ k.rot_map.T).reshape(bsz, 4, 4)
    gq = gq + _mat_col(gqq + gqq.transpose(0, 2, 1), q)
    return gp, gq, gv, gw, gacc, gamat


class ReplicaRollout(torch.autograd.Function):
    """(states (B, T+1, 13), substates (B, T, n, 13), clamp_hits (B,)) = rollout(state0 (B, 13) with
    unit q, lin_acc (B, T, 3), amat (B, T, 3, 9)); only ``states`` is differentiable.

    Computed in float64 numpy on the CPU; results come back in the inputs' dtype and device."""

    @staticmethod
    def forward(ctx, state0, lin_acc, amat, consts: AdjointConsts):
        x0 = state0.detach().cpu().double().numpy()
        acc_np = lin_acc.detach().cpu().double().numpy()
        amat_np = amat.detach().cpu().double().numpy()
        p, q, v, w = x0[:, 0:3], x0[:, 3:7], x0[:, 7:10], x0[:, 10:13]
        n_frames, bsz = acc_np.shape[1], x0.shape[0]
        out = np.empty((bsz, n_frames + 1, 13))
        sub = np.empty((bsz, n_frames, consts.substeps, 13))
        hits = np.zeros(bsz, dtype=np.int64)
        out[:, 0] = x0
        tape = []
        with np.errstate(over="ignore", invalid="ignore"):  # blow-ups are flagged by the caller
            for t in range(n_frames):
                acc_t, amat_t = acc_np[:, t], amat_np[:, t]
                frame = []
                for s in range(consts.substeps):
                    sub[:, t, s, 0:3], sub[:, t, s, 3:7], sub[:, t, s, 7:10], sub[:, t, s, 10:13] = p, q, v, w
                    forced = s < consts.force_substeps
                    (p, q, v, w), saved = _forward_substep(p, q, v, w, acc_t if forced else consts.gravity,
                                                           amat_t if forced else None, consts)
                    hits += (np.abs(saved[9]) > VELOCITY_CLAMP).any(1) | (np.abs(saved[10]) > VELOCITY_CLAMP).any(1)
                    frame.append(saved)
                tape.append(frame)
                out[:, t + 1, 0:3], out[:, t + 1, 3:7], out[:, t + 1, 7:10], out[:, t + 1, 10:13] = p, q, v, w
        ctx.tape, ctx.consts = tape, consts
        ctx.meta = (acc_np.shape, amat_np.shape, state0.dtype, state0.device)

        def back(x):
            return torch.from_numpy(x).to(dtype=state0.dtype, device=state0.device)

        sub_t, hits_t = back(sub), torch.from_numpy(hits)
        ctx.mark_non_differentiable(sub_t, hits_t)
        return back(out), sub_t, hits_t

    @staticmethod
    def backward(ctx, grad_states, _grad_sub=None, _grad_hits=None):
        k = ctx.consts
        acc_shape, amat_shape, dtype, device = ctx.meta
        gs_np = grad_states.detach().cpu().double().numpy()
        g_acc = np.zeros(acc_shape)
        g_amat = np.zeros(amat_shape)
        n_frames = acc_shape[1]
        g = gs_np[:, n_frames]
        gp, gq, gv, gw = g[:, 0:3], g[:, 3:7], g[:, 7:10], g[:, 10:13]
        for t in range(n_frames - 1, -1, -1):
            for s in range(k.substeps - 1, -1, -1):
                gp, gq, gv, gw, gacc, gamat = _backward_substep(gp, gq, gv, gw, ctx.tape[t][s], k)
                if s < k.force_substeps:
                    g_acc[:, t] += gacc
                    g_amat[:, t] += gamat
            g = gs_np[:, t]
            gp, gq, gv, gw = gp + g[:, 0:3], gq + g[:, 3:7], gv + g[:, 7:10], gw + g[:, 10:13]
        g_state0 = np.concatenate([gp, gq, gv, gw], axis=1)

        def back(x):
            return torch.from_numpy(x).to(dtype=dtype, device=device)

        return back(g_state0), back(g_acc), back(g_amat), None
