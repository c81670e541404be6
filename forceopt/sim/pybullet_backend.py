"""The reference backend: the object as a free btMultiBody in a PyBullet DIRECT world (DESIGN.md §4).

What it does, and why:
- One DIRECT client per thread of each process, created lazily (thread-local, checked against
  ``os.getpid()`` so a forked worker opens its own instead of sharing its parent's handle). Two
  threads never share a client, so their reset/apply/step sequences cannot interleave (a shared
  client did: 8 of 120 rollouts per thread differed from the serial result). A thread's client lives
  as long as the thread's storage.
- One body per object and client, created once (cached by object identity, removed when the object
  is collected). A batch may mix objects: samples are grouped by object and parameters.
  The body has no collision shape: the held object touches nothing but the hand, and no two cached
  bodies can ever interact.
- Inertia is explicit (the batch's, :class:`forceopt.sim.bodies.BodyBatch`). btMultiBody only takes a
  diagonal inertia, so the body frame *inside* PyBullet is the principal frame ``B = O·A`` of that
  inertia (A: principal axes, columns in the object frame);
  poses are converted at the boundary (``q_B = q_O ⊗ q_A``), and contact points are expressed in B.
  An object whose inertia is already diagonal uses A = I (no conversion at all).
- Damping zeroed (SI mode) or set to Bullet's default law (compat mode).
- Forces are re-applied before every substep (Bullet clears them after each ``stepSimulation``): the
  frame's net force at the COM plus the torque ``τ = Σ (R c_i) × F_i`` with lever arms from the
  *current* pose. τ is linear in R, ``τ = A_F · vec(R)``, with the (3, 9) matrix A_F built once per
  frame from forces and contacts — this replaces 5 force calls plus per-substep Python vector math by
  one small matmul and 2 calls. Rollouts (and body-frame or float32-lever-arm frames) read the pose
  before every substep for it; its 18 non-zero entries and the net force come as one flat row per frame.
- Independent frames (``step_frames``: finite differences, 87 per Jacobian) run the same loop, one
  reset per frame. Every substep's torque is aimed with the pose Bullet reports there, never with a
  prediction of it: the reference stands on PyBullet alone (docs/notes.md, "Simulator core"). Stepping
  many bodies in one world does not help: Bullet's step cost per body grows with their number, 1.9 µs
  at 1 body, 7 µs at 64.
- Quaternion sign: PyBullet rebuilds q from a rotation matrix, so its sign can flip between reads.
  Every returned quaternion is put in the hemisphere of the previous frame's (⟨q_t, q_{t-1}⟩ ≥ 0;
  for a single step, of the input state's q). The torch replica never flips sign within a rollout,
  so the two agree exactly as long as a frame turns the body by less than π (half-angle < π/2);
  beyond that the replica's q_t has ⟨q_t, q_{t-1}⟩ < 0 and the two differ by sign — compare up to
  sign (every test and metric does).
- btMultiBody clamps every world component of v and ω to ±100 after each substep; the replica
  replicates that clamp, so no guard is needed here.
"""

from __future__ import annotations

import gc
import os
import threading
import weakref
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import pybullet

from forceopt.errors import check_shape
from forceopt.geometry.kinematics import torque_matrices
from forceopt.geometry.rotations import quat_conjugate, quat_multiply, rotmat_to_unitquat
from forceopt.sim.base import STATE_DIM, Rollout, RolloutInfo
from forceopt.sim.bodies import BodyBatch, ObjectCalls, refuse_grad
from forceopt.sim.compat import float32_lever_arms, prepare_contacts
from forceopt.sim.params import VELOCITY_CLAMP, Dynamics
from forceopt.sim.validate import as_array, check_batch_inputs


@dataclass(eq=False)
class _Body:
    """A cached PyBullet body for one object in one client.

    Attributes:
        uid: PyBullet body id.
        dyn_key: the (mass, moments, damping) currently set on the body, to skip redundant calls.
    """

    uid: int
    dyn_key: tuple = ()
    frames: dict = field(default_factory=dict)  # inertia bytes -> _Frame (eigh + quaternion: ~1 ms)


@dataclass(eq=False)
class _Frame:
    """The principal frame of one inertia: moments (3,), axes A (3, 3) columns in the object frame
    (det +1); ``to_body``/``to_object`` (4, 4) right-multiplication matrices, ``q_O @ to_body =
    q_O ⊗ q_A`` and ``q_B @ to_object = q_B ⊗ q_A⁻¹`` (None when A = I: no conversion at all)."""

    moments: np.ndarray
    axes: np.ndarray
    to_body: np.ndarray | None
    to_object: np.ndarray | None


@dataclass(eq=False)
class _World:
    """One DIRECT client of this thread with its bodies and the world settings last applied."""

    cid: int
    pid: int
    bodies: weakref.WeakKeyDictionary = field(default_factory=weakref.WeakKeyDictionary)
    world_key: tuple = ()


# Thread-local (and checked against the pid, so forked children never reuse a parent's client).
_LOCAL = threading.local()


def _world() -> _World:
    pid = os.getpid()
    w = getattr(_LOCAL, "world", None)
    if w is None or w.pid != pid or not pybullet.isConnected(physicsClientId=w.cid):
        w = _World(cid=pybullet.connect(pybullet.DIRECT), pid=pid)
        _LOCAL.world = w
    return w


def _remove_body(world: _World, uid: int) -> None:
    if os.getpid() == world.pid and pybullet.isConnected(physicsClientId=world.cid):
        pybullet.removeBody(uid, physicsClientId=world.cid)


def _principal_frame(inertia: np.ndarray) -> _Frame:
    """The principal frame of ``inertia`` (3, 3); A = I when it is already diagonal."""
    if not np.any(inertia - np.diag(np.diag(inertia))):
        return _Frame(np.diag(inertia).copy(), np.eye(3), None, None)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    q_axes = rotmat_to_unitquat(axes)
    eye = np.eye(4)  # q ↦ q ⊗ b is linear in q: rows are e_i ⊗ b
    return _Frame(moments, axes, quat_multiply(eye, q_axes), quat_multiply(eye, quat_conjugate(q_axes)))


def _groups(bodies: BodyBatch) -> list[tuple[object, Dynamics, np.ndarray]]:
    """Samples of ``bodies`` grouped by object and parameters: (object, dynamics, row indices)."""
    mass, inertia, _, gravity = bodies.numpy_params()
    key = np.concatenate([mass[:, None], inertia.reshape(-1, 9), gravity], axis=1)
    first = bodies.objects[0]
    if all(o is first for o in bodies.objects) and (key == key[0]).all():  # the common case, fast
        return [(first, bodies.dynamics(0), np.arange(len(bodies)))]
    obj_ids = np.array([id(o) for o in bodies.objects], dtype=np.int64)
    out = []
    for oid in dict.fromkeys(obj_ids.tolist()):
        rows = np.flatnonzero(obj_ids == oid)
        _, first, inverse = np.unique(key[rows], axis=0, return_index=True, return_inverse=True)
        for g, i0 in enumerate(first):
            sel = rows[inverse.ravel() == g]
            out.append((bodies.objects[rows[i0]], bodies.dynamics(int(rows[i0])), sel))
    return out


class PyBulletSimulator(ObjectCalls):
    """Reference simulator (name ``"pybullet"``): numpy (or tensors without grad) in, float64 numpy out.

    States are ``[p(3) COM, q(4) XYZW, v(3), ω(3)]`` in the world frame; forces (…, K, 3) N world
    frame; contacts (…, K, 3) m object frame. float32 inputs are computed in float64 (exact: every
    float32 is a float64), like every numpy backend.
    """

    name = "pybullet"

    # ------------------------------------------------------------------ setup
    def _prepare(self, obj, dyn: Dynamics) -> tuple[int, int, _Frame]:
        world = _world()
        cid = world.cid
        body = world.bodies.get(obj)
        if body is None:
            uid = pybullet.createMultiBody(baseMass=float(dyn.mass), baseCollisionShapeIndex=-1,
                                           physicsClientId=cid)
            body = _Body(uid)
            world.bodies[obj] = body
            weakref.finalize(obj, _remove_body, world, uid)
        inertia = np.asarray(dyn.inertia, float)
        frame = body.frames.get(inertia.tobytes())
        if frame is None:
            frame = body.frames[inertia.tobytes()] = _principal_frame(inertia)
        key = (dyn.mass, tuple(frame.moments), dyn.damping)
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
        return cid, body.uid, frame

    # ------------------------------------------------------------------ core loop
    def _run(self, obj, dyn: Dynamics, states: np.ndarray, forces: np.ndarray, contacts: np.ndarray,
             chain: bool, want_sub: bool = False, lever32: bool = False, body_frame: bool = False):
        """Integrate frames. ``chain``: forces (T, K, 3), one rollout from states[0] -> (T+1, 13);
        else N independent single frames from states (N, 13), forces (N, K, 3) -> (N, 13).
        ``contacts`` (K, 3) or (N, K, 3) object frame. Also returns the substep states (T, n, 13)
        (``want_sub``, chained only; else None) and the count of read states at the ±100 bound.
        ``lever32``: each frame's torque from the authors' float32 lever arms at its start pose.
        ``body_frame``: forces held in the body frame (LINK_FRAME), F_B = R₀ᵀF at the frame start."""
        cid, uid, frame = self._prepare(obj, dyn)
        n = forces.shape[0]
        c_body = contacts @ frame.axes  # object frame -> principal frame B (row vectors)
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported after the rollout
            f = forces * dyn.force_scale
            # Per frame one flat row: the 18 non-zero torque coefficients, then the net force. One
            # tolist of (N, 21) instead of nested (N, 3, 9) lists: the nested conversion and its
            # per-frame unpacking cost more than a bare rollout's Python overhead (~8 µs a frame).
            coefs = _torque_coefficients(torque_matrices(f, c_body if c_body.ndim == 3 else c_body[None]))
            rows_in = np.concatenate([np.broadcast_to(coefs, (n, 18)), f.sum(axis=-2)], axis=1).tolist()
        n_force, n_free = dyn.force_substeps, dyn.substeps - dyn.force_substeps
        # Object frame O -> PyBullet's principal body frame B = O·A, vectorised before the loop.
        inputs = states
        if frame.to_body is not None:
            inputs = states.copy()
            inputs[:, 3:7] = states[:, 3:7] @ frame.to_body

        get_pose, get_mat = pybullet.getBasePositionAndOrientation, pybullet.getMatrixFromQuaternion
        apply_f, apply_t = pybullet.applyExternalForce, pybullet.applyExternalTorque
        step, world_frame, link_frame = pybullet.stepSimulation, pybullet.WORLD_FRAME, pybullet.LINK_FRAME
        reset_pose, reset_vel = pybullet.resetBasePositionAndOrientation, pybullet.resetBaseVelocity
        get_vel = pybullet.getBaseVelocity

        # Positional client ids and plain Python lists below: keyword parsing and numpy scalar
        # conversions each cost ~0.2-0.5 µs per call in this hot loop (~30 µs per frame in all).
        rows: list = []
        sub_rows: list = []
        s_list = inputs.tolist()
        for t in range(n):
            if t == 0 or not chain:  # a chained rollout resets only once: Bullet's state carries on
                s_in = s_list[t]
                reset_pose(uid, s_in[0:3], s_in[3:7], cid)
                reset_vel(uid, s_in[7:10], s_in[10:13], cid)
            # A[a, a, :] = 0 (ε_aad = 0), so row a of τ = A·vec(R) needs only the other two rows of
            # R: 18 products, on local names (scalar Python beats a numpy call ~3x at this size).
            if lever32:
                pos, quat = get_pose(uid, cid)
                q_o = np.asarray(quat) @ frame.to_object if frame.to_object is not None else np.asarray(quat)
                c_t = contacts if contacts.ndim == 2 else contacts[t]
                with np.errstate(over="ignore", invalid="ignore"):
                    c_eff = float32_lever_arms(np.asarray(pos), q_o, c_t) @ frame.axes
                    rows_in[t][:18] = _torque_coefficients(torque_matrices(f[t][None], c_eff[None]))[0].tolist()
            if body_frame:  # net force at the COM and torque, both in the (principal) body frame
                _, quat = get_pose(uid, cid)
                f_b = f[t] @ np.asarray(get_mat(quat)).reshape(3, 3)  # rows (R₀ᵀF)ᵀ
                c_t = c_body if c_body.ndim == 2 else c_body[t]
                fnet_b, tau_b = f_b.sum(0).tolist(), np.cross(c_t, f_b).sum(0).tolist()
                for _ in range(n_force):
                    if want_sub:
                        pos, quat = get_pose(uid, cid)
                        lin, ang = get_vel(uid, cid)
                        sub_rows.append(pos + quat + lin + ang)
                    apply_f(uid, -1, fnet_b, (0.0, 0.0, 0.0), link_frame, cid)
                    apply_t(uid, -1, tau_b, link_frame, cid)
                    step(cid)
                for _ in range(n_free):
                    if want_sub:
                        pos, quat = get_pose(uid, cid)
                        lin, ang = get_vel(uid, cid)
                        sub_rows.append(pos + quat + lin + ang)
                    step(cid)
                pos, quat = get_pose(uid, cid)
                lin, ang = get_vel(uid, cid)
                rows.append(pos + quat + lin + ang)
                continue
            row = rows_in[t]
            x3, x4, x5, x6, x7, x8, y0, y1, y2, y6, y7, y8, z0, z1, z2, z3, z4, z5 = row[:18]
            fnet = row[18:]
            for _ in range(n_force):
                pos, quat = get_pose(uid, cid)
                if want_sub:
                    lin, ang = get_vel(uid, cid)
                    sub_rows.append(pos + quat + lin + ang)
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = get_mat(quat)
                tau = (x3 * r3 + x4 * r4 + x5 * r5 + x6 * r6 + x7 * r7 + x8 * r8,
                       y0 * r0 + y1 * r1 + y2 * r2 + y6 * r6 + y7 * r7 + y8 * r8,
                       z0 * r0 + z1 * r1 + z2 * r2 + z3 * r3 + z4 * r4 + z5 * r5)
                apply_f(uid, -1, fnet, pos, world_frame, cid)
                apply_t(uid, -1, tau, world_frame, cid)
                step(cid)
            for _ in range(n_free):
                if want_sub:
                    pos, quat = get_pose(uid, cid)
                    lin, ang = get_vel(uid, cid)
                    sub_rows.append(pos + quat + lin + ang)
                step(cid)
            pos, quat = get_pose(uid, cid)
            lin, ang = get_vel(uid, cid)
            rows.append(pos + quat + lin + ang)
        out = np.array(rows, dtype=float).reshape(-1, STATE_DIM)
        sub = np.array(sub_rows, dtype=float).reshape(-1, STATE_DIM) if want_sub else None
        if frame.to_object is not None:  # B -> O
            out[:, 3:7] = out[:, 3:7] @ frame.to_object
            if sub is not None:
                sub[:, 3:7] = sub[:, 3:7] @ frame.to_object
        read = out if sub is None else np.concatenate([out, sub])
        hits = int((np.abs(read[:, 7:13]) >= VELOCITY_CLAMP).any(1).sum())
        # Sign continuity: with the input's q (independent frames) or the previous frame's (a chain:
        # cumulative product of the step-to-step signs).
        if chain:
            prev = np.concatenate([states[:1, 3:7], out[:-1, 3:7]])
            flips = np.cumprod(np.where((out[:, 3:7] * prev).sum(1) < 0, -1.0, 1.0))
            out[:, 3:7] *= flips[:, None]
            if sub is not None:  # each substep state in the hemisphere of its frame's start
                sub = sub.reshape(n, dyn.substeps, STATE_DIM)
                start = np.concatenate([states[:1, 3:7], out[:-1, 3:7]])
                sub[..., 3:7] *= np.where((sub[..., 3:7] * start[:, None]).sum(-1) < 0, -1.0, 1.0)[..., None]
            return np.concatenate([states[:1], out]), sub, hits
        out[:, 3:7] *= np.where((out[:, 3:7] * states[:, 3:7]).sum(1) < 0, -1.0, 1.0)[:, None]
        return out, None, hits

    # ------------------------------------------------------------------ the protocol
    def rollout(self, bodies: BodyBatch, state0, forces, contacts, substeps: bool = False) -> Rollout:
        """state0 (B, 13), forces (B, T, K, 3) N world, contacts (B, K, 3) or (K, 3) m object frame ->
        :class:`Rollout` (float64 numpy states (B, T+1, 13); a non-finite sample is flagged, not raised).
        ``info.clamp_hits`` counts the read states (frame ends; every substep with ``substeps``) at
        the ±100 bound — PyBullet does not expose the pre-clamp value."""
        s, f, c = check_batch_inputs(bodies, state0, forces, contacts)
        f, c = prepare_contacts(bodies, f, c)
        lever32, body_frame = _lever32(bodies), bodies.force_frame == "body"
        b, n_frames = f.shape[0], f.shape[1]
        states = np.empty((b, n_frames + 1, STATE_DIM))
        sub = np.empty((b, n_frames, bodies.substeps, STATE_DIM)) if substeps else None
        hits = np.zeros(b, dtype=np.int64)
        for obj, dyn, rows in _groups(bodies):
            for i in rows:
                states[i], sub_i, hits[i] = self._run(obj, dyn, s[i:i + 1], f[i], c[i], chain=True,
                                                      want_sub=substeps, lever32=lever32,
                                                      body_frame=body_frame)
                if substeps:
                    sub[i] = sub_i
        return Rollout(states, sub, RolloutInfo(hits, ~np.isfinite(states).all(axis=(1, 2))))

    def step_frames(self, bodies: BodyBatch, states, forces, contacts) -> np.ndarray:
        """N independent one-frame steps (reset + substeps + read each): states (N, 13), forces
        (N, K, 3) N world, contacts (N, K, 3) or (K, 3) m object frame -> next states (N, 13)."""
        refuse_grad(forces=forces)
        f_in = as_array("forces", forces)
        check_shape("forces", f_in, (None, None, 3))
        s, f, c = check_batch_inputs(bodies, states, f_in[:, None], contacts, frames=True)
        f, c = prepare_contacts(bodies, f, c)
        lever32, body_frame = _lever32(bodies), bodies.force_frame == "body"
        out = np.empty_like(s)
        for obj, dyn, rows in _groups(bodies):
            with _cyclic_gc_paused():
                out[rows] = self._run(obj, dyn, s[rows], f[rows, 0], c[rows], chain=False,
                                      lever32=lever32, body_frame=body_frame)[0]
        return out

    def frame_model(self, obj, config, steps=None):
        """The fit's per-object frame model on PyBullet: central differences with ``steps``
        (:class:`forceopt.sim.finite_diff.FDFrameModel`)."""
        from forceopt.sim.finite_diff import FDFrameModel

        return FDFrameModel(self, obj, config, steps)

    def frame_jacobians(self, bodies: BodyBatch, states, forces, contacts, steps=None):
        """Central-difference Jacobians of N frames (the paper's eq. 2, ``steps`` default FDSteps()),
        all 87·N perturbed frames in one :meth:`step_frames` call."""
        from forceopt.sim.finite_diff import FDSteps, fd_frame_jacobians

        return fd_frame_jacobians(self, bodies, states, forces, contacts, steps or FDSteps())


# A[a, a, :] = 0 (ε_aad = 0): row a of τ = A·vec(R) reads only the other two rows of R.
_TORQUE_ROWS = np.repeat([0, 1, 2], 6)
_TORQUE_COLS = np.array([3, 4, 5, 6, 7, 8, 0, 1, 2, 6, 7, 8, 0, 1, 2, 3, 4, 5])


def _torque_coefficients(amats: np.ndarray) -> np.ndarray:
    """(N, 3, 9) torque matrices -> (N, 18) their non-zero entries, row 0's R-rows 1-2, row 1's R-rows
    0 and 2, row 2's R-rows 0-1 (the order the PyBullet loop unpacks)."""
    return amats[:, _TORQUE_ROWS, _TORQUE_COLS]


@contextmanager
def _cyclic_gc_paused():
    """Pause Python's cyclic garbage collector (restored on exit if it was on). The frame loop
    creates no reference cycles, but its ~10⁵ live per-frame lists and result tuples make the
    collector's full passes walk them repeatedly: ~7 % of a 640-frame FD call. Process-wide, so
    with threads the collector may resume early — that costs time only, never results."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _lever32(bodies: BodyBatch) -> bool:
    compat = bodies.config.compat
    return compat is not None and compat.float32
