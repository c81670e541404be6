"""The replica's rollout as one ``torch.autograd.Function`` with a hand-written backward (adjoint).

Why hand-written: a 10-frame clip is 80 substeps of ~30 tiny batched ops each; plain autograd
records ~2,500 graph nodes and its per-node overhead, not arithmetic, dominates at B = 64. Here the
forward runs without a graph, saves each substep's intermediates, and the backward walks the
substeps in reverse with the closed-form vector-Jacobian products below (~2× fewer, graph-free ops).
``ReplicaSimulator(backward="autograd")`` keeps the plain-autograd path; tests compare the two and
run ``torch.autograd.gradcheck`` on this one. Double backward is not supported.

Substep (row vectors (B, n), R (B, 3, 3) from q; same formulas as :mod:`forceopt.sim.replica`):
  vec R = vec(q qᵀ) M;  ω_B = Rᵀω;  g = ω_B × Iω_B;  α_B = I⁻¹(A·vec R − g);  α = R α_B
  v⁻ = v + (a − c(1+|v|)v) dt;  ω⁻ = ω + (α − c(1+|ω|)ω) dt;  v', ω' = clamp(v⁻, ω⁻, ±100)
  p' = p + v' dt;  dq = [ω' s(|ω'|²), h(|ω'|²)];  u = dq ⊗ q;  q' = u / |u|
with a = ΣF/m + g the frame's linear acceleration and A (3, 9) its body-torque matrix (both zero-
force/gravity-only on the substeps of an impulse frame that carry no force).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from forceopt.sim.params import VELOCITY_CLAMP

_SMALL_ANGLE = 0.001
_TAYLOR_C = 0.020833333333  # Bullet's ≈ 1/48


@dataclass(frozen=True)
class AdjointConsts:
    """Constants of one rollout (tensors of the rollout's dtype).

    Attributes:
        inertia, inertia_inv: (3, 3) body-frame inertia about the COM and its inverse (symmetric).
        rot_map: (16, 9) vec(q qᵀ) -> vec R.  qmul_map: (16, 4) vec(a bᵀ) -> a ⊗ b.
        gravity: (B, 3) m/s² (the acceleration of substeps that carry no force).
        dt: substep, s.  substeps / force_substeps: per frame.  damping: Bullet's c (0 = off).
    """

    inertia: torch.Tensor
    inertia_inv: torch.Tensor
    rot_map: torch.Tensor
    qmul_map: torch.Tensor
    gravity: torch.Tensor
    dt: float
    substeps: int
    force_substeps: int
    damping: float


def _forward_substep(p, q, v, w, acc, amat, k: AdjointConsts):
    """One substep (no graph); returns the new (p, q, v, w) and what the backward needs."""
    dt, c, bsz = k.dt, k.damping, q.shape[0]
    vec_r = (q.unsqueeze(2) * q.unsqueeze(1)).reshape(bsz, 16) @ k.rot_map
    rot = vec_r.view(bsz, 3, 3)
    w_b = torch.bmm(w.unsqueeze(1), rot).squeeze(1)
    iw_b = w_b @ k.inertia.T  # (I ω_B)ᵀ
    rhs = -torch.linalg.cross(w_b, iw_b)
    if amat is not None:
        rhs = rhs + torch.bmm(amat, vec_r.unsqueeze(2)).squeeze(2)
    alpha_b = rhs @ k.inertia_inv.T  # (I⁻¹ rhs)ᵀ
    alpha = torch.bmm(rot, alpha_b.unsqueeze(2)).squeeze(2)
    nv = nw = None
    if c:
        nv = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
        nw = torch.linalg.vector_norm(w, dim=-1, keepdim=True)
        acc = acc - c * (1 + nv) * v
        alpha = alpha - c * (1 + nw) * w
    v_pre, w_pre = v + acc * dt, w + alpha * dt
    v1 = v_pre.clamp(-VELOCITY_CLAMP, VELOCITY_CLAMP)
    w1 = w_pre.clamp(-VELOCITY_CLAMP, VELOCITY_CLAMP)
    p1 = p + v1 * dt
    ww = (w1 * w1).sum(-1, keepdim=True)
    small = ww < _SMALL_ANGLE ** 2
    angle = torch.sqrt(torch.where(small, torch.ones_like(ww), ww))
    half = (0.5 * dt) * angle
    sn, cs = torch.sin(half), torch.cos(half)
    sinc = torch.where(small, 0.5 * dt - (dt * dt * dt) * _TAYLOR_C * ww, sn / angle)
    ch = torch.where(small, 1.0 - (0.125 * dt * dt) * ww, cs)
    dq = torch.cat([w1 * sinc, ch], dim=-1)
    u = (dq.unsqueeze(2) * q.unsqueeze(1)).reshape(bsz, 16) @ k.qmul_map
    nu = torch.linalg.vector_norm(u, dim=-1, keepdim=True)
    q1 = u / nu
    saved = (q, vec_r, w, w_b, iw_b, alpha_b, v, nv, nw, v_pre, w_pre, w1, small, angle, sn, cs, sinc,
             dq, nu, q1, amat)
    return (p1, q1, v1, w1), saved


def _backward_substep(gp, gq1, gv1, gw1, saved, k: AdjointConsts):
    """Vector-Jacobian product of one substep: grads of (p', q', v', ω') -> grads of (p, q, v, ω),
    of the frame's acceleration a (B, 3) and of its torque matrix A (B, 3, 9) (None if unforced)."""
    (q, vec_r, w, w_b, iw_b, alpha_b, v, nv, nw, v_pre, w_pre, w1, small, angle, sn, cs, sinc,
     dq, nu, q1, amat) = saved
    dt, c, bsz = k.dt, k.damping, q.shape[0]
    rot = vec_r.view(bsz, 3, 3)
    gv1 = gv1 + gp * dt
    # q' = u/|u|
    gu = (gq1 - q1 * (q1 * gq1).sum(-1, keepdim=True)) / nu
    # u = vec(dq qᵀ) T  ->  G_ij = Σ_k T[ij, k] gu_k
    gmat = (gu @ k.qmul_map.T).view(bsz, 4, 4)
    gdq = torch.bmm(gmat, q.unsqueeze(2)).squeeze(2)
    gq = torch.bmm(dq.unsqueeze(1), gmat).squeeze(1)
    # dq = [ω' s, h] with s, h functions of |ω'|²
    gw1 = gw1 + gdq[:, :3] * sinc
    gs = (gdq[:, :3] * w1).sum(-1, keepdim=True)
    gh = gdq[:, 3:]
    inv2a = 0.5 / angle
    ds = torch.where(small, torch.full_like(angle, -(dt * dt * dt) * _TAYLOR_C),
                     (0.5 * dt * cs * angle - sn) / (angle * angle) * inv2a)
    dh = torch.where(small, torch.full_like(angle, -0.125 * dt * dt), -sn * (0.5 * dt) * inv2a)
    gw1 = gw1 + (2.0 * (gs * ds + gh * dh)) * w1
    # clamp (gradient passes where the bound is not exceeded, as torch.clamp's)
    gv_pre = gv1 * (v_pre.abs() <= VELOCITY_CLAMP)
    gw_pre = gw1 * (w_pre.abs() <= VELOCITY_CLAMP)
    gacc, galpha = gv_pre * dt, gw_pre * dt
    gv, gw = gv_pre, gw_pre
    if c:
        # d[(1+|x|)x]/dx = (1+|x|) I + x xᵀ/|x|  (0 at x = 0)
        gv = gv - c * ((1 + nv) * gacc + v * ((v * gacc).sum(-1, keepdim=True) / nv.clamp_min(1e-300)))
        gw = gw - c * ((1 + nw) * galpha + w * ((w * galpha).sum(-1, keepdim=True) / nw.clamp_min(1e-300)))
    # α = R α_B
    galpha_b = torch.bmm(galpha.unsqueeze(1), rot).squeeze(1)
    grot = galpha.unsqueeze(2) * alpha_b.unsqueeze(1)
    grhs = galpha_b @ k.inertia_inv
    gamat = None
    gvec_r = None
    if amat is not None:
        gamat = grhs.unsqueeze(2) * vec_r.unsqueeze(1)
        gvec_r = torch.bmm(grhs.unsqueeze(1), amat).squeeze(1)
    # rhs ∋ −(ω_B × Iω_B):  (a×b)·g = a·(b×g) = b·(g×a)
    gw_b = torch.linalg.cross(grhs, iw_b) + torch.linalg.cross(w_b, grhs) @ k.inertia
    # ω_B = Rᵀω
    gw = gw + torch.bmm(rot, gw_b.unsqueeze(2)).squeeze(2)
    grot = grot + w.unsqueeze(2) * gw_b.unsqueeze(1)
    gvec = grot.reshape(bsz, 9) if gvec_r is None else grot.reshape(bsz, 9) + gvec_r
    gqq = (gvec @ k.rot_map.T).view(bsz, 4, 4)
    gq = gq + torch.bmm(gqq + gqq.transpose(1, 2), q.unsqueeze(2)).squeeze(2)
    return gp, gq, gv, gw, gacc, gamat


class ReplicaRollout(torch.autograd.Function):
    """states (B, T+1, 13) = rollout(state0 (B, 13) with unit q, lin_acc (B, T, 3), amat (B, T, 3, 9))."""

    @staticmethod
    def forward(ctx, state0, lin_acc, amat, consts: AdjointConsts):
        p, q, v, w = state0[:, 0:3], state0[:, 3:7], state0[:, 7:10], state0[:, 10:13]
        n_frames = lin_acc.shape[1]
        out = [state0]
        tape = []
        for t in range(n_frames):
            acc_t, amat_t = lin_acc[:, t], amat[:, t]
            frame = []
            for s in range(consts.substeps):
                forced = s < consts.force_substeps
                (p, q, v, w), saved = _forward_substep(p, q, v, w, acc_t if forced else consts.gravity,
                                                       amat_t if forced else None, consts)
                frame.append(saved)
            tape.append(frame)
            out.append(torch.cat([p, q, v, w], dim=-1))
        ctx.tape, ctx.consts = tape, consts
        ctx.shapes = (lin_acc.shape, amat.shape)
        return torch.stack(out, dim=1)

    @staticmethod
    def backward(ctx, grad_states):
        k = ctx.consts
        g_acc = grad_states.new_zeros(ctx.shapes[0])
        g_amat = grad_states.new_zeros(ctx.shapes[1])
        n_frames = g_acc.shape[1]
        g = grad_states[:, n_frames]
        gp, gq, gv, gw = g[:, 0:3], g[:, 3:7], g[:, 7:10], g[:, 10:13]
        for t in range(n_frames - 1, -1, -1):
            for s in range(k.substeps - 1, -1, -1):
                gp, gq, gv, gw, gacc, gamat = _backward_substep(gp, gq, gv, gw, ctx.tape[t][s], k)
                if s < k.force_substeps:
                    g_acc[:, t] += gacc
                    g_amat[:, t] += gamat
            g = grad_states[:, t]
            gp, gq, gv, gw = gp + g[:, 0:3], gq + g[:, 3:7], gv + g[:, 7:10], gw + g[:, 10:13]
        return torch.cat([gp, gq, gv, gw], dim=-1), g_acc, g_amat, None
