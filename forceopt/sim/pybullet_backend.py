"""The reference backend: the object as a free btMultiBody in a PyBullet DIRECT world (DESIGN.md §4).

What it does, and why:
- One DIRECT client per process, created lazily and cached under ``os.getpid()`` so a forked worker
  (joblib, multiprocessing) opens its own instead of sharing its parent's socket-less handle.
- One body per object, created once (cached by object identity, removed when the object is collected).
  The body has no collision shape: the held object touches nothing but the hand, and no two cached
  bodies can ever interact.
- Inertia is explicit. btMultiBody only takes a diagonal inertia, so the body frame *inside* PyBullet
  is the object's principal frame ``B = O·A`` (A: principal axes, columns in the object frame);
  poses are converted at the boundary (``q_B = q_O ⊗ q_A``), and contact points are expressed in B.
  An object whose inertia is already diagonal uses A = I (no conversion at all).
- Damping zeroed (SI mode) or set to Bullet's default law (compat mode).
- Forces are re-applied before every substep (Bullet clears them after each ``stepSimulation``): the
  frame's net force at the COM plus the torque ``τ = Σ (R c_i) × F_i`` with lever arms from the
  *current* pose. τ is linear in R, ``τ = A_F · vec(R)``, with the (3, 9) matrix A_F built once per
  frame from forces and contacts — this replaces 5 force calls plus per-substep Python vector math by
  one small matmul and 2 calls, which is what makes an 87-rollout Jacobian take a few ms.
- Quaternion sign: PyBullet rebuilds q from a rotation matrix, so its sign can flip between reads.
  Every returned quaternion is made continuous with the previous frame's (⟨q_t, q_{t-1}⟩ ≥ 0; for a
  single step, with the input state's q), which is also the path the replica integrates.
- btMultiBody clamps every world component of v and ω to ±100 after each substep; the replica
  replicates that clamp, so no guard is needed here.
"""

from __future__ import annotations

import os
import weakref
from dataclasses import dataclass, field

import numpy as np
import pybullet

from forceopt.geometry.rotations import quat_conjugate, quat_multiply, rotmat_to_unitquat
from forceopt.sim.base import STATE_DIM, SimConfig
from forceopt.sim.params import Dynamics, resolve_dynamics
from forceopt.sim.validate import (
    check_contacts,
    check_forces,
    check_frame_batch,
    check_rollout_inputs,
    check_state,
    check_states_finite,
)

# Levi-Civita symbol: (a × b)_i = ε_ijk a_j b_k.
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def torque_matrices(forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """(N, 3, 9) matrices A with ``Σ_i (R c_i) × F_i = A @ R.reshape(9)`` (R row-major).

    Args:
        forces: (N, K, 3) world frame, N.
        contacts: (N, K, 3) or (1, K, 3) body frame, m.
    From (R c) × F = ε_abd (R_bc c_c) F_d: A[a, b, c] = Σ_i ε_abd F_id c_ic — two matmuls
    (E_iab = Σ_d ε_abd F_id, then Σ_i E_iab c_ic), much faster than a 3-operand einsum.
    """
    e = forces @ _EPS.reshape(9, 3).T  # (N, K, 9): Σ_d ε_abd F_id
    a = np.swapaxes(e, -1, -2) @ contacts  # (N, 9, 3)
    return a.reshape(a.shape[:-2] + (3, 9))


@dataclass(eq=False)
class _Body:
    """A cached PyBullet body for one object.

    Attributes:
        uid: PyBullet body id.
        axes: (3, 3) principal axes A (columns, object frame); identity when the inertia is diagonal.
        q_axes: XYZW quaternion of A, or None when A = I.
        to_body, to_object: (4, 4) right-multiplication matrices, ``q_O @ to_body = q_O ⊗ q_A`` and
            ``q_B @ to_object = q_B ⊗ q_A⁻¹`` (one matmul per batch; None when A = I).
        moments: (3,) principal moments of the object's own inertia, kg·m².
        dyn_key: the (mass, moments, damping) currently set on the body, to skip redundant calls.
    """

    uid: int
    axes: np.ndarray
    q_axes: tuple[float, float, float, float] | None
    moments: np.ndarray
    to_body: np.ndarray | None = None
    to_object: np.ndarray | None = None
    dyn_key: tuple = ()


@dataclass(eq=False)
class _World:
    """One DIRECT client of this process with its bodies and the world settings last applied."""

    cid: int
    pid: int
    bodies: weakref.WeakKeyDictionary = field(default_factory=weakref.WeakKeyDictionary)
    world_key: tuple = ()


# Process-local cache (keyed by pid so forked children never reuse a parent's client).
_WORLDS: dict[int, _World] = {}


def _world() -> _World:
    pid = os.getpid()
    w = _WORLDS.get(pid)
    if w is None or not pybullet.isConnected(physicsClientId=w.cid):
        w = _World(cid=pybullet.connect(pybullet.DIRECT), pid=pid)
        _WORLDS[pid] = w
    return w


def _remove_body(world: _World, uid: int) -> None:
    if os.getpid() == world.pid and pybullet.isConnected(physicsClientId=world.cid):
        pybullet.removeBody(uid, physicsClientId=world.cid)


def _principal_frame(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moments (3,) and axes A (3, 3), det +1; A = I when ``inertia`` is already diagonal."""
    if not np.any(inertia - np.diag(np.diag(inertia))):
        return np.diag(inertia).copy(), np.eye(3)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return moments, axes


class PyBulletSimulator:
    """Reference simulator (name ``"pybullet"``): numpy in, numpy out, float64.

    States are ``[p(3) COM, q(4) XYZW, v(3), ω(3)]`` in the world frame; forces (…, K, 3) N world
    frame; contacts (…, K, 3) m object frame.
    """

    name = "pybullet"

    # ------------------------------------------------------------------ setup
    def _prepare(self, obj, dyn: Dynamics) -> tuple[int, _Body]:
        world = _world()
        cid = world.cid
        body = world.bodies.get(obj)
        if body is None:
            moments, axes = _principal_frame(np.asarray(obj.inertia, float))
            uid = pybullet.createMultiBody(baseMass=float(obj.mass), baseCollisionShapeIndex=-1,
                                           physicsClientId=cid)
            q_axes = (None if np.array_equal(axes, np.eye(3))
                      else tuple(float(x) for x in rotmat_to_unitquat(axes)))
            body = _Body(uid, axes, q_axes, moments)
            if q_axes is not None:  # q ↦ q ⊗ b is linear in q: rows are e_i ⊗ b
                eye = np.eye(4)
                body.to_body = quat_multiply(eye, np.asarray(q_axes))
                body.to_object = quat_multiply(eye, quat_conjugate(np.asarray(q_axes)))
            world.bodies[obj] = body
            weakref.finalize(obj, _remove_body, world, uid)
        # Mass override scales the inertia, so the principal axes stay those of the object.
        scale = dyn.mass / float(obj.mass)
        key = (dyn.mass, tuple(body.moments * scale), dyn.damping)
        if body.dyn_key != key:
            pybullet.changeDynamics(body.uid, -1, mass=dyn.mass, localInertiaDiagonal=list(key[1]),
                                    linearDamping=dyn.damping, angularDamping=dyn.damping,
                                    physicsClientId=cid)
            body.dyn_key = key
        wkey = (dyn.dt, tuple(dyn.gravity))
        if world.world_key != wkey:
            pybullet.setTimeStep(dyn.dt, physicsClientId=cid)
            pybullet.setGravity(*(float(g) for g in dyn.gravity), physicsClientId=cid)
            world.world_key = wkey
        return cid, body

    # ------------------------------------------------------------------ core loop
    def _run(self, obj, states: np.ndarray, forces: np.ndarray, contacts: np.ndarray,
             config: SimConfig, chain: bool) -> np.ndarray:
        """Integrate frames. ``chain``: forces (T, K, 3), one rollout from states[0] -> (T+1, 13);
        else N independent single frames from states (N, 13), forces (N, K, 3) -> (N, 13).
        ``contacts`` (K, 3) or (N, K, 3) object frame."""
        dyn = resolve_dynamics(obj, config)
        cid, body = self._prepare(obj, dyn)
        uid = body.uid
        n = forces.shape[0]
        c_body = contacts @ body.axes  # object frame -> principal frame B (row vectors)
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported after the rollout
            f = forces * dyn.force_scale
            amats = torque_matrices(f, c_body if c_body.ndim == 3 else c_body[None]).tolist()
            fnets = f.sum(axis=-2).tolist()
        n_force, n_free = dyn.force_substeps, dyn.substeps - dyn.force_substeps
        # Object frame O -> PyBullet's principal body frame B = O·A, vectorised before the loop.
        inputs = states
        if body.q_axes is not None:
            inputs = states.copy()
            inputs[:, 3:7] = states[:, 3:7] @ body.to_body

        get_pose, get_mat = pybullet.getBasePositionAndOrientation, pybullet.getMatrixFromQuaternion
        apply_f, apply_t = pybullet.applyExternalForce, pybullet.applyExternalTorque
        step, world_frame = pybullet.stepSimulation, pybullet.WORLD_FRAME
        reset_pose, reset_vel = pybullet.resetBasePositionAndOrientation, pybullet.resetBaseVelocity
        get_vel = pybullet.getBaseVelocity

        # Positional client ids and plain Python lists below: keyword parsing and numpy scalar
        # conversions each cost ~0.2-0.5 µs per call in this hot loop (~30 µs per frame in all).
        rows: list = []
        s_list = inputs.tolist()
        for t in range(n):
            if t == 0 or not chain:  # a chained rollout resets only once: Bullet's state carries on
                s_in = s_list[t]
                reset_pose(uid, s_in[0:3], s_in[3:7], cid)
                reset_vel(uid, s_in[7:10], s_in[10:13], cid)
            # A[a, a, :] = 0 (ε_aad = 0), so row a of τ = A·vec(R) needs only the other two rows of
            # R: 18 products, on local names (scalar Python beats a numpy call ~3x at this size).
            (a0, a1, a2), fnet = amats[t], fnets[t]
            _, _, _, x3, x4, x5, x6, x7, x8 = a0
            y0, y1, y2, _, _, _, y6, y7, y8 = a1
            z0, z1, z2, z3, z4, z5, _, _, _ = a2
            for _ in range(n_force):
                pos, quat = get_pose(uid, cid)
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = get_mat(quat)
                tau = (x3 * r3 + x4 * r4 + x5 * r5 + x6 * r6 + x7 * r7 + x8 * r8,
                       y0 * r0 + y1 * r1 + y2 * r2 + y6 * r6 + y7 * r7 + y8 * r8,
                       z0 * r0 + z1 * r1 + z2 * r2 + z3 * r3 + z4 * r4 + z5 * r5)
                apply_f(uid, -1, fnet, pos, world_frame, cid)
                apply_t(uid, -1, tau, world_frame, cid)
                step(cid)
            for _ in range(n_free):
                step(cid)
            pos, quat = get_pose(uid, cid)
            lin, ang = get_vel(uid, cid)
            rows.append(pos + quat + lin + ang)
        out = np.array(rows, dtype=float).reshape(-1, STATE_DIM)
        if body.q_axes is not None:  # B -> O
            out[:, 3:7] = out[:, 3:7] @ body.to_object
        # Sign continuity: with the input's q (independent frames) or the previous frame's (a chain:
        # cumulative product of the step-to-step signs).
        if chain:
            prev = np.concatenate([states[:1, 3:7], out[:-1, 3:7]])
            flips = np.cumprod(np.where((out[:, 3:7] * prev).sum(1) < 0, -1.0, 1.0))
            out[:, 3:7] *= flips[:, None]
            return np.concatenate([states[:1], out])
        out[:, 3:7] *= np.where((out[:, 3:7] * states[:, 3:7]).sum(1) < 0, -1.0, 1.0)[:, None]
        return out

    # ------------------------------------------------------------------ public API
    def rollout(self, obj, state0, forces, contacts, config: SimConfig) -> np.ndarray:
        """States (T+1, 13) from state0 (13,), forces (T, K, 3) N world, contacts (K, 3) m object frame."""
        s, f, c = check_rollout_inputs(state0, forces, contacts)
        states = self._run(obj, s[None], f, c, config, chain=True)
        check_states_finite(states)
        return states

    def step_frame(self, obj, state, forces, contacts, config: SimConfig) -> np.ndarray:
        """Next state (13,) after one video frame from state (13,), forces (K, 3), contacts (K, 3)."""
        s = check_state("state", state)
        f = check_forces("forces", np.asarray(forces, float)[None])
        c = check_contacts("contacts", contacts, f.shape[1])
        states = self._run(obj, s[None], f, c, config, chain=True)
        check_states_finite(states)
        return states[1]

    def step_frames(self, obj, states, forces, contacts, config: SimConfig) -> np.ndarray:
        """N independent one-frame steps (reset + substeps + read each): states (N, 13), forces
        (N, K, 3) N world, contacts (N, K, 3) or (K, 3) m object frame -> next states (N, 13)."""
        s, f, c = check_frame_batch(states, forces, contacts)
        out = self._run(obj, s, f, c, config, chain=False)
        check_states_finite(out, "step_frames", chained=False)
        return out
