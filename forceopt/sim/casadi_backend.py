"""The CasADi backend: the same integrator as the torch replica, in CasADi symbols, with exact
Jacobians at C speed — what the fit's solvers (IPOPT, least_squares) linearise.

One substep of dt, in btMultiBody's order (DESIGN.md §4), the same formulas as
:mod:`forceopt.sim.torch_backend` (body-frame gyroscopic term, Bullet's half-angle quaternion
update with its Taylor branch and constant and its π/4 angular-motion limit, damping, the ±100
clamp):

1. v ← clamp(v + (ΣF/m + g − c(1+|v|)v)·dt, ±100)
2. ω ← clamp(ω + (R I⁻¹(τ_B − ω_B × I ω_B) − c(1+|ω|)ω)·dt, ±100),  ω_B = Rᵀω, τ_B = Σ c_i × RᵀF_i
3. p ← p + v·dt
4. q ← normalise(exp(ω·dt) ⊗ q)

Forces scaled by the compat multiplier, held over ``force_substeps`` of the frame's substeps (all:
zero-order hold; 1: the authors' impulse). The input quaternion is renormalised first, so
derivatives w.r.t. the 13 raw numbers are those of f∘n (as the torch backend's and the paper's FD).

Finite everywhere, ω = 0 and v = 0 included: no norm is differentiated where it is zero (the
quaternion update is a function of |ω|² whose unused branch sees a safe value, and the damping's
|v| is guarded), unlike a ``norm_2(ω)`` whose derivative is 0/0 at rest.

A frame's Jacobians are products of the substeps' (13×13 times 13×43) chained at the MX level and
expanded to one SX graph — far cheaper than one SX Jacobian of the unrolled frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import torch

from forceopt.geometry.kinematics import quat_multiply_ca, unitquat_to_rotmat_ca
from forceopt.sim.base import STATE_DIM, Rollout, RolloutInfo, SimConfig
from forceopt.sim.bodies import BodyBatch, ObjectCalls, refuse_grad
from forceopt.sim.compat import float32_lever_arms, prepare_contacts
from forceopt.sim.integrator import ANGULAR_LIMIT, SMALL_ANGLE, TAYLOR_C
from forceopt.sim.params import VELOCITY_CLAMP, resolve_dynamics
from forceopt.sim.validate import check_batch_inputs


@dataclass(frozen=True)
class _Spec:
    """What the compiled graph depends on (the rest — mass, inertia, gravity — are its inputs)."""

    n_contacts: int
    substeps: int
    force_substeps: int
    dt: float
    force_scale: float
    damping: float
    body_frame: bool = False


def _safe_norm(x):
    """|x| with derivative 0 (not 0/0) at x = 0."""
    xx = ca.dot(x, x)
    pos = xx > 0
    return ca.if_else(pos, ca.sqrt(ca.if_else(pos, xx, 1.0)), 0.0)


def _clamp(x):
    """±100 per component, NaN passing through as in Bullet and torch.clamp (fmin/fmax would drop it)."""
    return ca.if_else(x > VELOCITY_CLAMP, VELOCITY_CLAMP, ca.if_else(x < -VELOCITY_CLAMP, -VELOCITY_CLAMP, x))


def _substep(x, forces, contacts, mass, inertia, inertia_inv, gravity, spec: _Spec, forced: bool):
    dt, c = spec.dt, spec.damping
    p, q, v, w = x[0:3], x[3:7], x[7:10], x[10:13]
    R = unitquat_to_rotmat_ca(q)
    w_b = R.T @ w
    rhs = -ca.cross(w_b, inertia @ w_b)
    acc = gravity
    if forced:  # body frame: ``forces`` are the frame's F_B, held in the body frame
        net = ca.DM.zeros(3)
        for i in range(spec.n_contacts):
            f_i = spec.force_scale * forces[3 * i:3 * i + 3]
            net = net + f_i
            rhs = rhs + ca.cross(contacts[3 * i:3 * i + 3], f_i if spec.body_frame else R.T @ f_i)
        acc = (R @ net if spec.body_frame else net) / mass + gravity
    alpha = R @ (inertia_inv @ rhs)
    if c:
        acc = acc - c * (1 + _safe_norm(v)) * v
        alpha = alpha - c * (1 + _safe_norm(w)) * w
    v = _clamp(v + acc * dt)
    w = _clamp(w + alpha * dt)
    p = p + v * dt
    ww = ca.dot(w, w)
    small = ww < SMALL_ANGLE ** 2
    angle = ca.sqrt(ca.if_else(small, 1.0, ww))
    angle = ca.if_else(ca.logic_and(ca.logic_not(small), angle * dt > ANGULAR_LIMIT), ANGULAR_LIMIT / dt, angle)
    half = (0.5 * dt) * angle
    sinc = ca.if_else(small, 0.5 * dt - dt ** 3 * TAYLOR_C * ww, ca.sin(half) / angle)
    cos_half = ca.if_else(small, 1.0 - (0.125 * dt * dt) * ww, ca.cos(half))
    q = quat_multiply_ca(ca.vertcat(w * sinc, cos_half), q)
    q = q / ca.norm_2(q)
    return ca.vertcat(p, q, v, w)


@dataclass(frozen=True, eq=False)
class FrameFunctions:
    """Compiled CasADi functions of one video frame, all with inputs
    ``(state (13), forces (3K), contacts (3K), mass, inertia (3,3), inertia_inv (3,3), gravity (3))``
    (forces (K, 3) world N and contacts (K, 3) object frame m, flattened row-major):

    step -> next_state (13); jac -> (next_state, d_state (13,13), d_force (13,3K), d_contact (13,3K));
    substep_forced / substep_free -> the state after one substep with / without the frame's force.
    """

    step: ca.Function
    jac: ca.Function
    substep_forced: ca.Function
    substep_free: ca.Function


@lru_cache(maxsize=32)
def frame_functions(spec: _Spec) -> FrameFunctions:
    """Build (once per spec, ~0.1 s) the frame functions of :class:`FrameFunctions`."""
    k = spec.n_contacts
    s, f, c = ca.SX.sym("state", STATE_DIM), ca.SX.sym("forces", 3 * k), ca.SX.sym("contacts", 3 * k)
    m, inertia, inertia_inv, g = (ca.SX.sym("mass"), ca.SX.sym("inertia", 3, 3),
                                  ca.SX.sym("inertia_inv", 3, 3), ca.SX.sym("gravity", 3))
    args = [s, f, c, m, inertia, inertia_inv, g]
    names = ["state", "forces", "contacts", "mass", "inertia", "inertia_inv", "gravity"]
    subs, sub_jacs = {}, {}
    for forced in (True, False):
        nxt = _substep(s, f, c, m, inertia, inertia_inv, g, spec, forced)
        subs[forced] = ca.Function("substep", args, [nxt])
        sub_jacs[forced] = ca.Function("substep_jac", args, [nxt, ca.jacobian(nxt, s), ca.jacobian(nxt, f),
                                                             ca.jacobian(nxt, c)])
    qn = s[3:7] / ca.norm_2(s[3:7])
    norm_s = ca.vertcat(s[0:3], qn, s[7:13])
    normalise = ca.Function("normalise", [s], [norm_s, ca.jacobian(norm_s, s)])

    margs = [ca.MX.sym("state", STATE_DIM), ca.MX.sym("forces", 3 * k), ca.MX.sym("contacts", 3 * k),
             ca.MX.sym("mass"), ca.MX.sym("inertia", 3, 3), ca.MX.sym("inertia_inv", 3, 3), ca.MX.sym("gravity", 3)]
    out, d_s = normalise(margs[0])
    d_f, d_c = ca.MX.zeros(STATE_DIM, 3 * k), ca.MX.zeros(STATE_DIM, 3 * k)
    f_in, df_ds, df_df = margs[1], ca.MX.zeros(3 * k, STATE_DIM), ca.MX.eye(3 * k)
    if spec.body_frame:  # F_B = R₀ᵀF from the (normalised) frame-start state, with its Jacobians
        rot0 = unitquat_to_rotmat_ca(s[3:7])
        f_b = ca.vertcat(*(rot0.T @ f[3 * i:3 * i + 3] for i in range(k)))
        to_body = ca.Function("to_body", [s, f], [f_b, ca.jacobian(f_b, s), ca.jacobian(f_b, f)])
        f_in, j_s, df_df = to_body(out, margs[1])
        df_ds = j_s @ d_s
    value = out
    for i in range(spec.substeps):
        forced = i < spec.force_substeps
        out, A, B, C = sub_jacs[forced](out, f_in, *margs[2:])
        d_s, d_f, d_c = A @ d_s + B @ df_ds, A @ d_f + B @ df_df, A @ d_c + C
        value = subs[forced](value, f_in, *margs[2:])
    # expand(): one flat SX graph each, evaluated by CasADi's virtual machine without MX call overhead.
    step = ca.Function("frame_step", margs, [value], names, ["next_state"]).expand()
    jac = ca.Function("frame_jac", margs, [out, d_s, d_f, d_c], names,
                      ["next_state", "d_state", "d_force", "d_contact"]).expand()
    # substep_forced takes the frame's forces as the backend holds them (world, or F_B in body frame)
    return FrameFunctions(step, jac, subs[True], subs[False])


def _spec(k: int, dt: float, substeps: int, force_substeps: int, force_scale: float, damping: float,
          body_frame: bool = False) -> _Spec:
    return _Spec(int(k), int(substeps), int(force_substeps), float(dt), float(force_scale), float(damping),
                 bool(body_frame))


def _to_body(state: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Forces (..., K, 3) world -> F_B = R(q)ᵀF in the body frame of the (unit) state's q."""
    from forceopt.geometry.rotations import unitquat_to_rotmat

    q = np.asarray(state, float)[..., 3:7]
    r = unitquat_to_rotmat(q / np.linalg.norm(q, axis=-1, keepdims=True))
    return np.einsum("...ji,...kj->...ki", r, forces)


class CasadiFrameModel:
    """One object's frame dynamics under one :class:`SimConfig` — the fit's model (exact Jacobians).

    ``step(state (13,), forces (K, 3), contacts (K, 3)) -> (13,)``; ``linearise(...) ->``
    :class:`forceopt.sim.finite_diff.FrameJacobian` of (13,), (13, 13), (13, 3K), (13, 3K);
    ``substep_states(states (T, 13), forces (T−1, K, 3), contacts (K, 3)) -> (T−1, n, 13)``.
    Picklable (the compiled functions are rebuilt in the receiving process).
    """

    name = "casadi"

    def __init__(self, obj, config: SimConfig, n_contacts: int | None = None):
        from forceopt.conventions import N_CONTACTS

        self.obj, self.config = obj, config
        dyn = resolve_dynamics(obj, config)
        self._params = (dyn.mass, np.asarray(dyn.inertia, float), np.linalg.inv(dyn.inertia),
                        np.asarray(dyn.gravity, float))
        k = N_CONTACTS if n_contacts is None else n_contacts
        self._body_frame = config.force_frame == "body"
        self._fns = frame_functions(_spec(k, dyn.dt, dyn.substeps, dyn.force_substeps, dyn.force_scale,
                                          dyn.damping, self._body_frame))
        self._force_substeps, self._substeps = dyn.force_substeps, dyn.substeps
        self._bodies = BodyBatch.from_objects([obj], config)
        compat = config.compat
        self._lever32 = compat is not None and compat.float32
        self._snap = compat is not None and compat.snap_to_vertices

    def _inputs(self, state, forces, contacts):
        """The frame's inputs after the compat conventions: flattened forces and (effective) contacts."""
        f, c = prepare_contacts(self._bodies, np.asarray(forces, float)[None, None],
                                np.asarray(contacts, float)[None])
        c = c[0]
        if self._lever32:
            s = np.asarray(state, float)
            c = float32_lever_arms(s[0:3], s[3:7] / np.linalg.norm(s[3:7]), c)
        return np.ravel(f[0, 0]), np.ravel(c)

    def __getstate__(self):
        return {"obj": self.obj, "config": self.config}

    def __setstate__(self, d):
        self.__init__(d["obj"], d["config"])

    def step(self, state, forces, contacts) -> np.ndarray:
        out = self._fns.step(state, *self._inputs(state, forces, contacts), *self._params)
        return np.asarray(out, float).ravel()

    def linearise(self, state, forces, contacts):
        from forceopt.sim.finite_diff import FrameJacobian

        nxt, ds, df, dc = self._fns.jac(state, *self._inputs(state, forces, contacts), *self._params)
        dc = np.zeros(np.shape(dc)) if self._snap else np.asarray(dc, float)  # snapping: piecewise constant
        return FrameJacobian(np.asarray(nxt, float).ravel(), np.asarray(ds, float), np.asarray(df, float), dc)

    def substep_states(self, states, forces, contacts) -> np.ndarray:
        """(T−1, n, 13) the state at the start of every substep of every frame, each frame started
        from ``states[t]`` (q renormalised) under ``forces[t]``."""
        n = self._substeps
        out = np.empty((len(forces), n, STATE_DIM))
        for t in range(len(forces)):
            s = np.asarray(states[t], float).copy()
            s[3:7] /= np.linalg.norm(s[3:7])
            f, c = self._inputs(s, forces[t], contacts)
            if self._body_frame:
                f = np.ravel(_to_body(s, f.reshape(-1, 3)))
            for i in range(n):
                out[t, i] = s
                fn = self._fns.substep_forced if i < self._force_substeps else self._fns.substep_free
                s = np.asarray(fn(s, f, c, *self._params), float).ravel()
        return out


def _sample_params(bodies: BodyBatch):
    mass, inertia, inertia_inv, gravity = bodies.numpy_params()
    return [(float(mass[i]), inertia[i], inertia_inv[i], gravity[i]) for i in range(len(bodies))]


def _lever32(bodies: BodyBatch) -> bool:
    compat = bodies.config.compat
    return compat is not None and compat.float32


def _numpy_inputs(bodies, state0, forces, contacts, frames: bool):
    return check_batch_inputs(bodies, state0, forces, contacts, frames=frames)


class CasadiSimulator(ObjectCalls):
    """The CasADi backend (name ``"casadi"``): numpy in (tensors without grad accepted), float64 numpy
    out; per-sample parameters from the :class:`BodyBatch`; the fit gets its model from
    :meth:`frame_model`."""

    name = "casadi"

    @staticmethod
    def _fns(bodies: BodyBatch, k: int) -> FrameFunctions:
        return frame_functions(_spec(k, bodies.dt, bodies.substeps, bodies.force_substeps,
                                     bodies.force_scale, bodies.damping, bodies.force_frame == "body"))

    def frame_model(self, obj, config: SimConfig) -> CasadiFrameModel:
        """The per-object frame model the fit linearises (see :class:`CasadiFrameModel`)."""
        return CasadiFrameModel(obj, config)

    def rollout(self, bodies: BodyBatch, state0, forces, contacts, substeps: bool = False) -> Rollout:
        """state0 (B, 13), forces (B, T, K, 3), contacts (B, K, 3) or (K, 3) -> :class:`Rollout`
        (float64 numpy; ``info.clamp_hits`` counts substeps ending with a v/ω component at ±100)."""
        s, f, c = _numpy_inputs(bodies, state0, forces, contacts, frames=False)
        f, c = prepare_contacts(bodies, f, c)
        lever32 = _lever32(bodies)
        b, n_frames, k = f.shape[0], f.shape[1], f.shape[2]
        fns = self._fns(bodies, k)
        params = _sample_params(bodies)
        states = np.empty((b, n_frames + 1, STATE_DIM))
        sub = np.empty((b, n_frames, bodies.substeps, STATE_DIM))
        hits = np.zeros(b, dtype=np.int64)
        for i in range(b):
            x = s[i].copy()
            states[i, 0] = x
            for t in range(n_frames):
                fi = np.ravel(_to_body(x, f[i, t]) if bodies.force_frame == "body" else f[i, t])
                ci = np.ravel(float32_lever_arms(x[0:3], x[3:7], c[i]) if lever32 else c[i])
                for j in range(bodies.substeps):
                    sub[i, t, j] = x
                    fn = fns.substep_forced if j < bodies.force_substeps else fns.substep_free
                    x = np.asarray(fn(x, fi, ci, *params[i]), float).ravel()
                    hits[i] += bool((np.abs(x[7:13]) >= VELOCITY_CLAMP).any())
                states[i, t + 1] = x
        return Rollout(states, sub if substeps else None,
                       RolloutInfo(hits, ~np.isfinite(states).all(axis=(1, 2))))

    def step_frames(self, bodies: BodyBatch, states, forces, contacts) -> np.ndarray:
        """N independent one-frame steps: states (N, 13), forces (N, K, 3), contacts (N, K, 3) or (K, 3)."""
        refuse_grad(forces=forces)
        f_in = forces.detach().cpu().numpy() if isinstance(forces, torch.Tensor) else np.asarray(forces, float)
        s, f, c = self._frame_inputs(bodies, states, f_in, contacts)
        fns = self._fns(bodies, f.shape[2])
        params = _sample_params(bodies)
        return np.stack([np.asarray(fns.step(s[i], np.ravel(f[i, 0]), np.ravel(c[i]), *params[i]), float).ravel()
                         for i in range(len(s))])

    def frame_jacobians(self, bodies: BodyBatch, states, forces, contacts):
        """Exact Jacobians of N frames (:class:`forceopt.sim.finite_diff.FrameJacobian`, float64)."""
        from forceopt.sim.finite_diff import FrameJacobian

        refuse_grad(forces=forces)
        f_in = forces.detach().cpu().numpy() if isinstance(forces, torch.Tensor) else np.asarray(forces, float)
        s, f, c = self._frame_inputs(bodies, states, f_in, contacts)
        fns = self._fns(bodies, f.shape[2])
        params = _sample_params(bodies)
        rows = [fns.jac(s[i], np.ravel(f[i, 0]), np.ravel(c[i]), *params[i]) for i in range(len(s))]
        jac = FrameJacobian(np.stack([np.asarray(r[0], float).ravel() for r in rows]),
                            *(np.stack([np.asarray(r[j], float) for r in rows]) for j in (1, 2, 3)))
        if bodies.config.compat is not None and bodies.config.compat.snap_to_vertices:
            jac = FrameJacobian(jac.next_state, jac.d_state, jac.d_force, np.zeros_like(jac.d_contact))
        return jac

    @staticmethod
    def _frame_inputs(bodies, states, f_in, contacts):
        """Validated frames with the compat conventions applied (contacts effective per frame)."""
        s, f, c = _numpy_inputs(bodies, states, f_in[:, None], contacts, frames=True)
        f, c = prepare_contacts(bodies, f, c)
        if _lever32(bodies):
            c = float32_lever_arms(s[:, 0:3], s[:, 3:7], c)
        return s, f, c
