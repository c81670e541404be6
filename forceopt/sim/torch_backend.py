"""The torch backend: an exact, batched, differentiable replica of PyBullet's free-body integrator.

One substep of dt, for B bodies at once, in the order btMultiBody does it (DESIGN.md §4), with
R = R(q) and the lever arms taken at the start of the substep:

1. v ← clamp(v + (ΣF/m + g − c(1+|v|)v)·dt, ±100)
2. ω ← clamp(ω + (I_w⁻¹(τ − ω × I_w ω) − c(1+|ω|)ω)·dt, ±100),  τ = Σ (R c_i) × F_i
3. p ← p + v·dt
4. q ← normalise(exp(ω·dt) ⊗ q), with Bullet's half-angle formula: axis = ω·sin(½|ω|dt)/|ω|, or its
   Taylor expansion ω·(½dt − dt³/48·|ω|²) when |ω| < 0.001 (Bullet's constant 0.020833333333);
   when |ω|·dt > π/4, Bullet's angular-motion limit puts π/(4·dt) for |ω| in both (ω is kept).

(c = 0 unless compat mode sets Bullet's default damping; the ±100 clamp is btMultiBody's.)

Speed (the fit and the learning loop call this thousands of times): every per-substep quantity is a
single batched op. R(q) is one matmul of the outer product q qᵀ by a constant (16, 9) map; the
body-frame torque is linear in R, τ_B = Rᵀτ = A·vec(R), with A (B, 3, 9) built once per *frame* from
the forces and contacts; the gyroscopic term is evaluated in the body frame (I constant, no 3×3
inverse per step); the quaternion product is one matmul of an outer product by a constant (16, 4)
map. These are mathematically identical to Bullet's formulas and agree to ~1e-15 per step.

The backward is torch's autograd through every op of :meth:`TorchSimulator._substep` (higher-order
derivatives, any device; why no hand-written adjoint: docs/notes.md, "Simulator core").

Quaternions are XYZW; the integrated path is continuous (q never flips sign within a rollout). The
PyBullet backend instead puts each frame's q in the hemisphere of the previous frame's; the two agree
while a frame turns the body by less than π and differ by sign beyond (compare up to sign).

Device and dtype: everything is computed on the inputs' device and in their dtype (constants are
built there).
"""

from __future__ import annotations

import numpy as np
import torch

from forceopt.errors import ForceoptError, check_shape
from forceopt.geometry.kinematics import QUATMUL_MAP, ROTMAT_MAP, body_torque_matrices
from forceopt.sim.base import STATE_DIM, Rollout, RolloutInfo
from forceopt.sim.bodies import BodyBatch, ObjectCalls
from forceopt.sim.compat import float32_lever_arms_torch, prepare_contacts
from forceopt.sim.integrator import ANGULAR_LIMIT, SMALL_ANGLE, TAYLOR_C
from forceopt.sim.params import VELOCITY_CLAMP
from forceopt.sim.validate import QUAT_NORM_TOL, check_frame_batch


def _tensor_inputs(bodies: BodyBatch, named: dict) -> tuple[list[torch.Tensor], torch.dtype, torch.device]:
    """The inputs as tensors of one dtype and device: those of the first tensor among them, else the
    bodies'. numpy inputs are converted; tensors of another dtype or device are refused (a silent cast
    would hide a float32/float64 or CPU/GPU mix-up, and would break the caller's gradient)."""
    ref = next((x for x in named.values() if isinstance(x, torch.Tensor)), None)
    dtype, device = (ref.dtype, ref.device) if ref is not None else (bodies.dtype, bodies.device)
    if not dtype.is_floating_point:
        raise ForceoptError(f"inputs: expected floating-point tensors, got {dtype}")
    out = []
    for name, x in named.items():
        if isinstance(x, torch.Tensor):
            if x.dtype != dtype or x.device != device:
                raise ForceoptError(f"{name}: dtype/device {x.dtype}/{x.device} differs from the other inputs' "
                                    f"{dtype}/{device}; convert it first")
            out.append(x)
        else:
            try:
                out.append(torch.as_tensor(np.asarray(x, float), dtype=dtype, device=device))
            except (TypeError, ValueError) as e:
                raise ForceoptError(f"{name}: expected an array of numbers ({e})") from None
    return out, dtype, device


class TorchSimulator(ObjectCalls):
    """The exact torch replica of the PyBullet backend (name ``"torch"``): batched over mixed
    objects, differentiable, on the inputs' device and in their dtype.

    Float policy: it computes in the dtype of its inputs. float64 is the reference (agreement with
    PyBullet ≤ 1e-9); float32 runs agree with float64 to float32 rounding (~1e-6 relative over a
    clip; tested) — use it for speed on a GPU, not for comparisons with PyBullet.
    """

    name = "torch"

    # ------------------------------------------------------------------ the protocol
    def rollout(self, bodies: BodyBatch, state0, forces, contacts, substeps: bool = False,
                normalize_q0: bool = True) -> Rollout:
        """Differentiable batched rollout.

        Args:
            bodies: B bodies (:class:`BodyBatch`; moved to the inputs' device and dtype here).
            state0: (B, 13) ``[p, q(xyzw), v, ω]`` world frame (SI).
            forces: (B, T, K, 3) world frame, N, one per video frame.
            contacts: (B, K, 3) or (K, 3) object frame, m.
            substeps: also return the state at the start of every substep (``Rollout.substates``).
            normalize_q0: divide q0 by its norm first (so derivatives w.r.t. the raw 13 numbers are
                those of the renormalised state, as in the paper's finite differences). With False,
                q0 must already be unit (to 1e-3); a non-unit q0 would integrate a scaled rotation.
        Returns:
            :class:`Rollout` with ``states`` (B, T+1, 13) torch (row 0 is state0, q0 normalised).
        Shapes are checked (cheap); values are not scanned for NaN here (hot path): ``info.nonfinite``
        flags samples that blew up.
        """
        if not isinstance(bodies, BodyBatch):
            raise ForceoptError(f"bodies: expected a BodyBatch, got {type(bodies).__name__}")
        (state0, forces, contacts), dtype, device = _tensor_inputs(
            bodies, {"state0": state0, "forces": forces, "contacts": contacts})
        check_shape("forces", forces, (None, None, None, 3))
        b, n_frames, k = forces.shape[0], forces.shape[1], forces.shape[2]
        check_shape("state0", state0, (b, STATE_DIM))
        check_shape("contacts", contacts, (k, 3) if contacts.dim() == 2 else (b, k, 3))
        if len(bodies) != b:
            raise ForceoptError(f"bodies: expected {b} bodies (one per sample), got {len(bodies)}")
        if contacts.dim() == 2:
            contacts = contacts.expand(b, k, 3)
        bodies = bodies.to(device=device, dtype=dtype)
        forces, contacts = prepare_contacts(bodies, forces, contacts)
        compat = bodies.config.compat
        lever32 = compat is not None and compat.float32
        body_frame = bodies.force_frame == "body"
        if body_frame and compat is not None and compat.float32:
            raise ForceoptError("force_frame: 'body' is not the authors' convention; use compat float32=False")
        q0 = state0[:, 3:7]
        qn = torch.linalg.vector_norm(q0, dim=-1, keepdim=True)
        if normalize_q0:
            state0 = torch.cat([state0[:, 0:3], q0 / qn, state0[:, 7:13]], dim=-1)
        elif bool(((qn - 1).abs() > QUAT_NORM_TOL).any()):
            raise ForceoptError(f"state0: with normalize_q0=False the quaternion must be unit, got norm "
                                f"{float(qn[((qn - 1).abs() > QUAT_NORM_TOL)][0]):.6g}")
        f = forces * bodies.force_scale if bodies.force_scale != 1.0 else forces
        lin = f.sum(dim=2) / bodies.mass[:, None, None] + bodies.gravity[:, None, :]  # (B, T, 3)
        amats = body_torque_matrices(f, contacts.unsqueeze(1).expand(b, n_frames, k, 3))  # (B, T, 3, 9)
        states, sub, hits = self._autograd_rollout(bodies, state0, lin, amats, substeps,
                                                   (f, contacts) if lever32 else None,
                                                   (f, contacts) if body_frame else None)
        with torch.no_grad():  # flags stay tensors on the device: no host sync in the hot path
            nonfinite = ~torch.isfinite(states).all(dim=2).all(dim=1)
        return Rollout(states, sub, RolloutInfo(hits, nonfinite))

    def step_frames(self, bodies: BodyBatch, states, forces, contacts):
        """N independent one-frame steps (one batch): states (N, 13), forces (N, K, 3), contacts
        (N, K, 3) or (K, 3) -> next states (N, 13) torch (differentiable)."""
        forces = forces[:, None] if isinstance(forces, torch.Tensor) else np.asarray(forces, float)[:, None]
        return self.rollout(bodies, states, forces, contacts).states[:, 1]

    def frame_model(self, obj, config):
        """The fit's frame model of ``obj`` with this backend's exact (autograd) Jacobians
        (:class:`forceopt.sim.finite_diff.JacobianFrameModel`)."""
        from forceopt.sim.finite_diff import JacobianFrameModel

        return JacobianFrameModel(self, obj, config)

    def frame_jacobians(self, bodies: BodyBatch, states, forces, contacts):
        """Exact (autograd) Jacobians of N independent frames as a float64 numpy
        :class:`forceopt.sim.finite_diff.FrameJacobian`: next_state (N, 13), d_state (N, 13, 13),
        d_force, d_contact (N, 13, 3K). Derivatives w.r.t. the raw 13 state numbers with q
        renormalised (as the paper's differences). One forward of batch 13·N (each output row's
        inputs replicated) and one backward."""
        from forceopt.sim.finite_diff import FrameJacobian

        s, f, c = check_frame_batch(states, forces, contacts)
        n, k = f.shape[0], f.shape[1]
        if c.ndim == 2:
            c = np.broadcast_to(c, (n, k, 3))
        rep = STATE_DIM
        dtype = torch.float64
        s_t = torch.tensor(np.repeat(s, rep, axis=0), dtype=dtype, requires_grad=True)
        f_t = torch.tensor(np.repeat(f, rep, axis=0), dtype=dtype, requires_grad=True)
        c_t = torch.tensor(np.repeat(c, rep, axis=0), dtype=dtype, requires_grad=True)
        bodies_rep = bodies.to(device="cpu", dtype=dtype).repeat_interleave(rep)
        nxt = self.rollout(bodies_rep, s_t, f_t[:, None], c_t).states[:, 1]  # (13N, 13)
        select = torch.eye(rep, dtype=dtype).repeat(n, 1)  # copy r of a frame differentiates output r
        grads = torch.autograd.grad((nxt * select).sum(), (s_t, f_t, c_t), allow_unused=True)
        gs, gf, gc = (torch.zeros_like(x) if g is None else g for g, x in zip(grads, (s_t, f_t, c_t)))
        value = nxt.detach().reshape(n, rep, rep)[:, 0].numpy()
        return FrameJacobian(value, gs.reshape(n, rep, rep).numpy(), gf.reshape(n, rep, 3 * k).numpy(),
                             gc.reshape(n, rep, 3 * k).numpy())

    # ------------------------------------------------------------------ the integrator
    def _autograd_rollout(self, bodies: BodyBatch, state0, lin, amats, want_sub: bool, lever32=None,
                          body=None):
        """``lever32``: (scaled forces (B, T, K, 3), contacts (B, K, 3)) to rebuild each frame's torque
        matrix from the authors' float32 lever arms at the frame-start pose; None: use ``amats``.
        ``body``: the same pair for body-frame forces — F_B = R₀ᵀF at the frame start, then held in
        the body frame: net force R·ΣF_B per substep, body torque Σ c × F_B constant."""
        b, n_frames = lin.shape[0], lin.shape[1]
        dtype, device = state0.dtype, state0.device
        # Constants on the inputs' device (a CPU constant would fail on any other device).
        consts = (bodies.inertia.transpose(1, 2), bodies.inertia_inv.transpose(1, 2),
                  torch.as_tensor(ROTMAT_MAP, dtype=dtype, device=device),
                  torch.as_tensor(QUATMUL_MAP, dtype=dtype, device=device))
        # Vectors are kept as (B, 1, n) rows so every product below is one bmm without reshapes.
        x0 = state0.unsqueeze(1)
        p, q, v, w = x0[..., 0:3], x0[..., 3:7], x0[..., 7:10], x0[..., 10:13]
        # Per frame (constant over its substeps): linear acceleration and torque matrices, unbound
        # once so that each frame's gradient is accumulated without a full-size zero buffer per use.
        lin_acc = lin.unsqueeze(2).unbind(1)  # T × (B, 1, 3)
        amats_t = amats.transpose(-1, -2).unbind(1)  # T × (B, 9, 3): τ_B row = vec(R) row @ Aᵀ
        gravity_b = bodies.gravity.unsqueeze(1)
        hits = torch.zeros(b, dtype=torch.int64, device=device)
        out, subs = [torch.cat([p, q, v, w], dim=-1)], []
        for t in range(n_frames):
            amat_t = amats_t[t]
            if lever32 is not None:
                f_all, c_obj = lever32
                c_eff = float32_lever_arms_torch(p[:, 0], q[:, 0], c_obj)
                amat_t = body_torque_matrices(f_all[:, t], c_eff).transpose(-1, -2)
            held = None
            if body is not None:
                f_all, c_obj = body
                rot0 = ((q.transpose(1, 2) * q).reshape(-1, 16) @ consts[2]).reshape(-1, 3, 3)
                f_b = torch.bmm(f_all[:, t], rot0)  # rows: (R₀ᵀF)ᵀ = Fᵀ R₀
                held = (f_b.sum(dim=1, keepdim=True) / bodies.mass[:, None, None],
                        torch.linalg.cross(c_obj, f_b, dim=-1).sum(dim=1, keepdim=True), gravity_b)
            for s in range(bodies.substeps):
                if want_sub:
                    subs.append(torch.cat([p, q, v, w], dim=-1).detach())
                forced = s < bodies.force_substeps
                p, q, v, w, hit = self._substep(p, q, v, w, lin_acc[t] if forced else gravity_b,
                                                amat_t if forced else None, bodies.damping, bodies.dt,
                                                *consts, held=held if forced else None)
                hits += hit
            out.append(torch.cat([p, q, v, w], dim=-1))
        sub = (torch.cat(subs, dim=1).reshape(b, n_frames, bodies.substeps, STATE_DIM)
               if want_sub else None)
        return torch.cat(out, dim=1), sub, hits

    @staticmethod
    def _substep(p, q, v, w, lin_acc, amat_t, damping, dt, inertia_t, inertia_inv_t, rot_map, qmul_map,
                 held=None):
        """One Bullet substep for (B, 1, n) row tensors; ``amat_t`` (B, 9, 3) or None (no force);
        ``inertia_t``/``inertia_inv_t`` (B, 3, 3) transposed (row vector @ Mᵀ = (M x)ᵀ); ``held``:
        body-frame forces (ΣF_B/m, τ_B, g) rows instead of ``lin_acc``/``amat_t``."""
        bsz = q.shape[0]
        rot_flat = (q.transpose(1, 2) * q).reshape(bsz, 1, 16) @ rot_map  # (B, 1, 9) = vec(R)
        rot = rot_flat.reshape(bsz, 3, 3)
        w_b = torch.bmm(w, rot)  # (Rᵀω)ᵀ = ωᵀR
        gyro = torch.linalg.cross(w_b, torch.bmm(w_b, inertia_t), dim=-1)
        if held is not None:
            lin_acc = torch.bmm(held[0], rot.transpose(1, 2)) + held[2]
            alpha_b = torch.bmm(held[1] - gyro, inertia_inv_t)
        elif amat_t is not None:
            alpha_b = torch.bmm(torch.bmm(rot_flat, amat_t) - gyro, inertia_inv_t)
        else:
            alpha_b = -torch.bmm(gyro, inertia_inv_t)
        alpha = torch.bmm(alpha_b, rot.transpose(1, 2))  # (R α_B)ᵀ
        if damping:
            c = damping
            lin_acc = lin_acc - c * (1 + torch.linalg.vector_norm(v, dim=-1, keepdim=True)) * v
            alpha = alpha - c * (1 + torch.linalg.vector_norm(w, dim=-1, keepdim=True)) * w
        v_pre, w_pre = v + lin_acc * dt, w + alpha * dt
        with torch.no_grad():
            hit = ((v_pre.abs() > VELOCITY_CLAMP).any(-1) | (w_pre.abs() > VELOCITY_CLAMP).any(-1))[:, 0]
        v = torch.clamp(v_pre, -VELOCITY_CLAMP, VELOCITY_CLAMP)
        w = torch.clamp(w_pre, -VELOCITY_CLAMP, VELOCITY_CLAMP)
        p = p + v * dt
        # q ← exp(ω dt) ⊗ q with Bullet's branch; the unused branch sees a safe |ω| so no NaN leaks
        # into gradients through torch.where. In the small branch cos(½|ω|dt) = 1 − ⅛dt²|ω|² to
        # within 1e-23 (|ω|dt < 1e-5), which avoids a second square root.
        ww = (w * w).sum(dim=-1, keepdim=True)
        small = ww < SMALL_ANGLE ** 2
        angle = torch.sqrt(torch.where(small, torch.ones_like(ww), ww))
        limited = ~small & (angle * dt > ANGULAR_LIMIT)  # Bullet's π/4 per substep (constant past it)
        angle = torch.where(limited, torch.full_like(angle, ANGULAR_LIMIT / dt), angle)
        half = (0.5 * dt) * angle
        sinc = torch.where(small, 0.5 * dt - (dt * dt * dt) * TAYLOR_C * ww, torch.sin(half) / angle)
        cos_half = torch.where(small, 1.0 - (0.125 * dt * dt) * ww, torch.cos(half))
        dq = torch.cat([w * sinc, cos_half], dim=-1)
        q = (dq.transpose(1, 2) * q).reshape(bsz, 1, 16) @ qmul_map
        q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
        return p, q, v, w, hit
