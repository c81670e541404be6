"""An exact, batched, differentiable replica of PyBullet's free-body integrator, in torch.

One substep of dt, for B bodies at once, in the order btMultiBody does it (DESIGN.md §4), with
R = R(q) and the lever arms taken at the start of the substep:

1. v ← clamp(v + (ΣF/m + g − c(1+|v|)v)·dt, ±100)
2. ω ← clamp(ω + (I_w⁻¹(τ − ω × I_w ω) − c(1+|ω|)ω)·dt, ±100),  τ = Σ (R c_i) × F_i
3. p ← p + v·dt
4. q ← normalise(exp(ω·dt) ⊗ q), with Bullet's half-angle formula: axis = ω·sin(½|ω|dt)/|ω|, or its
   Taylor expansion ω·(½dt − dt³/48·|ω|²) when |ω| < 0.001 (Bullet's constant 0.020833333333).

(c = 0 unless compat mode sets Bullet's default damping; the ±100 clamp is btMultiBody's.)

Speed (the fit and the learning loop call this thousands of times): every per-substep quantity is a
single batched op. R(q) is one matmul of the outer product q qᵀ by a constant (16, 9) map; the
body-frame torque is linear in R, τ_B = Rᵀτ = A·vec(R), with A (B, 3, 9) built once per *frame* from
the forces and contacts; the gyroscopic term is evaluated in the body frame (I constant, no 3×3
inverse per step); the quaternion product is one matmul of an outer product by a constant (16, 4)
map. These are mathematically identical to Bullet's formulas and agree to ~1e-15 per step.

Two backward modes: ``"adjoint"`` (default) runs the substeps as one autograd Function with a
hand-written backward (:mod:`forceopt.sim.replica_adjoint`, ~2.5x faster at B = 64; no double
backward, no vmap); ``"autograd"`` records every op of :meth:`ReplicaSimulator._substep` (higher-order
derivatives, any device). Tests hold the two equal and gradcheck the adjoint.

Quaternions are XYZW; the integrated path is continuous (q never flips sign), which is the sign
convention the PyBullet backend restores on its output.
"""

from __future__ import annotations

import numpy as np
import torch

from forceopt.errors import ForceoptError, check_shape
from forceopt.sim.base import STATE_DIM, SimConfig
from forceopt.sim.params import VELOCITY_CLAMP, Dynamics, resolve_dynamics
from forceopt.sim.replica_adjoint import _SMALL_ANGLE, _TAYLOR_C, AdjointConsts, ReplicaRollout
from forceopt.sim.validate import (
    check_frame_batch,
    check_rollout_inputs,
    check_states_finite,
)

BACKWARDS = ("adjoint", "autograd")



def _levi_civita() -> np.ndarray:
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    return eps


def _rotmat_map() -> np.ndarray:
    """(16, 9) M with vec(R(q)) = vec(q qᵀ) @ M for unit XYZW q (homogeneous quadratic form)."""
    m = np.zeros((4, 4, 3, 3))
    x, y, z, w = range(4)

    def put(i, j, terms):
        for (a, b), coef in terms:
            m[a, b, i, j] += coef

    put(0, 0, [((w, w), 1), ((x, x), 1), ((y, y), -1), ((z, z), -1)])
    put(1, 1, [((w, w), 1), ((x, x), -1), ((y, y), 1), ((z, z), -1)])
    put(2, 2, [((w, w), 1), ((x, x), -1), ((y, y), -1), ((z, z), 1)])
    put(0, 1, [((x, y), 2), ((z, w), -2)])
    put(1, 0, [((x, y), 2), ((z, w), 2)])
    put(0, 2, [((x, z), 2), ((y, w), 2)])
    put(2, 0, [((x, z), 2), ((y, w), -2)])
    put(1, 2, [((y, z), 2), ((x, w), -2)])
    put(2, 1, [((y, z), 2), ((x, w), 2)])
    return m.reshape(16, 9)


def _quatmul_map() -> np.ndarray:
    """(16, 4) T with a ⊗ b = vec(a bᵀ) @ T for XYZW quaternions (Hamilton product)."""
    t = np.zeros((4, 4, 4))
    x, y, z, w = range(4)
    for (i, j, k, s) in [
        (w, x, x, 1), (x, w, x, 1), (y, z, x, 1), (z, y, x, -1),
        (w, y, y, 1), (x, z, y, -1), (y, w, y, 1), (z, x, y, 1),
        (w, z, z, 1), (x, y, z, 1), (y, x, z, -1), (z, w, z, 1),
        (w, w, w, 1), (x, x, w, -1), (y, y, w, -1), (z, z, w, -1),
    ]:
        t[i, j, k] = s
    return t.reshape(16, 4)


_EPS_NP, _ROT_NP, _QMUL_NP = _levi_civita(), _rotmat_map(), _quatmul_map()


def body_torque_matrices(forces: torch.Tensor, contacts: torch.Tensor) -> torch.Tensor:
    """(..., 3, 9) A with body-frame torque ``Rᵀ Σ_i (R c_i) × F_i = c_i × (Rᵀ F_i) = A @ vec(R)``.

    Args:
        forces: (..., K, 3) world frame, N.
        contacts: (..., K, 3) object frame, m (same leading dims as ``forces``).
    (c × RᵀF)_a = ε_abd c_b R_ed F_e, so A[a, e, d] = Σ_i ε_abd c_ib F_ie (vec(R) row-major: e·3+d).
    """
    eps = torch.as_tensor(_EPS_NP, dtype=forces.dtype)
    a = torch.einsum("abd,...ib,...ie->...aed", eps, contacts, forces)
    return a.reshape(a.shape[:-3] + (3, 9))


class ReplicaSimulator:
    """Exact torch replica of the PyBullet backend (name ``"replica"``), batched, autograd, float64.

    ``rollout_torch`` is the differentiable batched entry point; ``rollout``/``step_frame`` are the
    numpy interface shared with the other backends.
    """

    name = "replica"

    def __init__(self, dtype: torch.dtype = torch.float64, backward: str = "adjoint"):
        """``backward``: "adjoint" (hand-written VJP, :mod:`forceopt.sim.replica_adjoint`; fast, no
        double backward) or "autograd" (plain autograd through every op; supports higher order)."""
        if backward not in BACKWARDS:
            raise ForceoptError(f"backward: unknown mode {backward!r}; valid: {', '.join(BACKWARDS)}")
        self.dtype = dtype
        self.backward = backward

    # ------------------------------------------------------------------ torch API
    def rollout_torch(self, obj, state0: torch.Tensor, forces: torch.Tensor, contacts: torch.Tensor,
                      config: SimConfig, normalize_q0: bool = True) -> torch.Tensor:
        """Differentiable batched rollout.

        Args:
            obj: RigidObject (mass kg, inertia (3, 3) body frame about the COM).
            state0: (B, 13) ``[p, q(xyzw), v, ω]`` world frame (SI).
            forces: (B, T, K, 3) world frame, N, one per video frame.
            contacts: (B, K, 3) or (K, 3) object frame, m.
            config: time discretisation, gravity, compat conventions.
            normalize_q0: divide q0 by its norm first (so derivatives w.r.t. the raw 13 numbers are
                those of the renormalised state, as in the paper's finite differences).
        Returns:
            (B, T+1, 13) states at every video frame; row 0 is state0 (q0 normalised).
        Shapes are checked (cheap); values are not scanned for NaN here (hot path) — the numpy
        ``rollout`` does that.
        """
        dyn = resolve_dynamics(obj, config)
        dt = dyn.dt
        dtype = self.dtype
        state0 = torch.as_tensor(state0, dtype=dtype)
        forces = torch.as_tensor(forces, dtype=dtype)
        contacts = torch.as_tensor(contacts, dtype=dtype)
        check_shape("forces", forces, (None, None, None, 3))
        b, n_frames, k = forces.shape[0], forces.shape[1], forces.shape[2]
        check_shape("state0", state0, (b, STATE_DIM))
        check_shape("contacts", contacts, (k, 3) if contacts.dim() == 2 else (b, k, 3))
        if contacts.dim() == 2:
            contacts = contacts.expand(b, k, 3)
        inertia = torch.as_tensor(dyn.inertia, dtype=dtype)
        inertia_inv = torch.linalg.inv(inertia)
        rot_map = torch.as_tensor(_ROT_NP, dtype=dtype)
        qmul_map = torch.as_tensor(_QMUL_NP, dtype=dtype)
        gravity = torch.as_tensor(dyn.gravity, dtype=dtype)

        if normalize_q0:
            q0 = state0[:, 3:7]
            state0 = torch.cat([state0[:, 0:3], q0 / torch.linalg.vector_norm(q0, dim=-1, keepdim=True),
                                state0[:, 7:13]], dim=-1)
        f = forces * dyn.force_scale if dyn.force_scale != 1.0 else forces
        if self.backward == "adjoint":
            lin = f.sum(dim=2) / dyn.mass + gravity  # (B, T, 3)
            amats = body_torque_matrices(f, contacts.unsqueeze(1).expand(b, n_frames, k, 3))
            consts = AdjointConsts(np.asarray(dyn.inertia, float), np.linalg.inv(dyn.inertia), _ROT_NP,
                                   _QMUL_NP, np.broadcast_to(np.asarray(dyn.gravity, float), (b, 3)), dt,
                                   dyn.substeps, dyn.force_substeps, dyn.damping)
            return ReplicaRollout.apply(state0, lin, amats, consts)
        # Vectors are kept as (B, 1, n) rows so every product below is one bmm without reshapes.
        x0 = state0.unsqueeze(1)
        p, q, v, w = x0[..., 0:3], x0[..., 3:7], x0[..., 7:10], x0[..., 10:13]
        # Per frame (constant over its substeps): linear acceleration and torque matrices, unbound
        # once so that each frame's gradient is accumulated without a full-size zero buffer per use.
        lin_acc = (f.sum(dim=2) / dyn.mass + gravity).unsqueeze(2).unbind(1)  # T × (B, 1, 3)
        amats_t = body_torque_matrices(f, contacts.unsqueeze(1).expand(b, n_frames, k, 3)) \
            .transpose(-1, -2).unbind(1)  # T × (B, 9, 3): τ_B row = vec(R) row @ Aᵀ
        gravity_b = gravity.expand(b, 1, 3)

        out = [torch.cat([p, q, v, w], dim=-1)]
        for t in range(n_frames):
            for s in range(dyn.substeps):
                forced = s < dyn.force_substeps
                p, q, v, w = self._substep(p, q, v, w, lin_acc[t] if forced else gravity_b,
                                           amats_t[t] if forced else None, dyn, dt,
                                           inertia, inertia_inv, rot_map, qmul_map)
            out.append(torch.cat([p, q, v, w], dim=-1))
        return torch.cat(out, dim=1)

    @staticmethod
    def _substep(p, q, v, w, lin_acc, amat_t, dyn: Dynamics, dt, inertia, inertia_inv, rot_map, qmul_map):
        """One Bullet substep for (B, 1, n) row tensors; ``amat_t`` (B, 9, 3) or None (no force)."""
        bsz = q.shape[0]
        rot_flat = (q.transpose(1, 2) * q).reshape(bsz, 1, 16) @ rot_map  # (B, 1, 9) = vec(R)
        rot = rot_flat.reshape(bsz, 3, 3)
        w_b = torch.bmm(w, rot)  # (Rᵀω)ᵀ = ωᵀR
        gyro = torch.linalg.cross(w_b, w_b @ inertia, dim=-1)
        if amat_t is not None:
            alpha_b = (torch.bmm(rot_flat, amat_t) - gyro) @ inertia_inv
        else:
            alpha_b = -(gyro @ inertia_inv)
        alpha = torch.bmm(alpha_b, rot.transpose(1, 2))  # (R α_B)ᵀ
        if dyn.damping:
            c = dyn.damping
            lin_acc = lin_acc - c * (1 + torch.linalg.vector_norm(v, dim=-1, keepdim=True)) * v
            alpha = alpha - c * (1 + torch.linalg.vector_norm(w, dim=-1, keepdim=True)) * w
        v = torch.clamp(v + lin_acc * dt, -VELOCITY_CLAMP, VELOCITY_CLAMP)
        w = torch.clamp(w + alpha * dt, -VELOCITY_CLAMP, VELOCITY_CLAMP)
        p = p + v * dt
        # q ← exp(ω dt) ⊗ q with Bullet's branch; the unused branch sees a safe |ω| so no NaN leaks
        # into gradients through torch.where. In the small branch cos(½|ω|dt) = 1 − ⅛dt²|ω|² to
        # within 1e-23 (|ω|dt < 1e-5), which avoids a second square root.
        ww = (w * w).sum(dim=-1, keepdim=True)
        small = ww < _SMALL_ANGLE ** 2
        angle = torch.sqrt(torch.where(small, torch.ones_like(ww), ww))
        half = (0.5 * dt) * angle
        sinc = torch.where(small, 0.5 * dt - (dt * dt * dt) * _TAYLOR_C * ww, torch.sin(half) / angle)
        cos_half = torch.where(small, 1.0 - (0.125 * dt * dt) * ww, torch.cos(half))
        dq = torch.cat([w * sinc, cos_half], dim=-1)
        q = (dq.transpose(1, 2) * q).reshape(bsz, 1, 16) @ qmul_map
        q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
        return p, q, v, w

    # ------------------------------------------------------------------ numpy interface
    def rollout(self, obj, state0, forces, contacts, config: SimConfig) -> np.ndarray:
        """States (T+1, 13) from state0 (13,), forces (T, K, 3) N world, contacts (K, 3) m object frame."""
        s, f, c = check_rollout_inputs(state0, forces, contacts)
        with torch.no_grad():
            states = self.rollout_torch(obj, torch.from_numpy(s)[None], torch.from_numpy(f)[None],
                                        torch.from_numpy(c), config)[0].numpy()
        check_states_finite(states)
        return states.astype(float, copy=False)

    def step_frame(self, obj, state, forces, contacts, config: SimConfig) -> np.ndarray:
        """Next state (13,) after one video frame from state (13,), forces (K, 3), contacts (K, 3)."""
        return self.rollout(obj, state, np.asarray(forces, float)[None], contacts, config)[1]

    def step_frames(self, obj, states, forces, contacts, config: SimConfig) -> np.ndarray:
        """N independent one-frame steps: states (N, 13), forces (N, K, 3), contacts (N, K, 3) or (K, 3)
        -> (N, 13), as one batch."""
        s, f, c = check_frame_batch(states, forces, contacts)
        with torch.no_grad():
            out = self.rollout_torch(obj, torch.from_numpy(s), torch.from_numpy(f)[:, None],
                                     torch.from_numpy(c), config)[:, 1].numpy()
        check_states_finite(out, "step_frames", chained=False)
        return out
