"""What only the PyBullet backend has: its quaternion-sign rule and its client/body caches (one
client per thread and process, one body per object)."""

from __future__ import annotations

import threading

import numpy as np
import pybullet

from forceopt.sim import SimConfig, make_simulator
from forceopt.sim.scenarios import random_scenario
from tests.common import assert_states_close, rng


def test_pybullet_quaternion_sign_is_continuous(box):
    """PyBullet rebuilds q from a matrix (sign may flip); the backend returns a continuous path."""
    sc = random_scenario(box, 30, rng(2))
    state0 = sc.state0.copy()
    state0[10:13] = [0.0, 9.0, 4.0]  # a fast spin passes w = 0 within the clip
    out = make_simulator("pybullet").rollout_object(box, state0, sc.forces * 0, sc.contacts, SimConfig())
    dots = (out[1:, 3:7] * out[:-1, 3:7]).sum(-1)
    assert (dots > 0).all()
    assert out[:, 6].min() < 0 < out[:, 6].max()  # the continuous path crosses w = 0


def test_one_client_per_process_and_one_body_per_object(box, cylinder, monkeypatch):
    """The client cache is checked against the pid (a forked worker must not reuse its parent's
    client) and bodies are keyed by object identity."""
    from forceopt.sim import pybullet_backend as pbb

    sim = make_simulator("pybullet")
    sc = random_scenario(box, 2, rng(0))
    sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig())
    world = pbb._world()
    uid = world.bodies[box].uid
    sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig())
    sim.rollout_object(cylinder, sc.state0, sc.forces, sc.contacts, SimConfig())
    assert pbb._world() is world and world.bodies[box].uid == uid
    assert world.bodies[cylinder].uid != uid
    monkeypatch.setattr(pbb.os, "getpid", lambda: -12345)  # as if in a forked child
    try:
        child = pbb._world()
        assert child is not world and child.cid != world.cid
        ref = sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig())
    finally:
        monkeypatch.undo()
        stale = pbb._LOCAL.world
        if stale is not world:
            pybullet.disconnect(stale.cid)
            pbb._LOCAL.world = world
    assert_states_close(ref, sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig()), atol=0.0)


def test_one_client_per_thread():
    """Two threads never share a client (a shared one interleaved reset/apply/step sequences)."""
    from forceopt.sim import pybullet_backend as pbb

    cids = {}

    def work(name):
        cids[name] = pbb._world().cid

    threads = [threading.Thread(target=work, args=(n,)) for n in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    main = pbb._world().cid
    assert len({cids["a"], cids["b"], main}) == 3


class _NaivePyBullet:
    """The textbook loop the backend's fast path must reproduce: every substep reads the pose, forms
    τ = Σ (R c_i) × F_i with numpy and applies the net force at the COM plus τ (world frame). Its own
    client; for an object whose inertia is diagonal (A = I, no principal-frame conversion)."""

    name = "naive"

    def __init__(self, obj, substeps: int, dt: float, gravity):
        assert not np.any(obj.inertia - np.diag(np.diag(obj.inertia)))
        self.cid = pybullet.connect(pybullet.DIRECT)
        self.uid = pybullet.createMultiBody(baseMass=float(obj.mass), baseCollisionShapeIndex=-1,
                                            physicsClientId=self.cid)
        pybullet.changeDynamics(self.uid, -1, mass=float(obj.mass),
                                localInertiaDiagonal=np.diag(obj.inertia).tolist(), linearDamping=0.0,
                                angularDamping=0.0, physicsClientId=self.cid)
        pybullet.setTimeStep(dt, physicsClientId=self.cid)
        pybullet.setGravity(*(float(g) for g in gravity), physicsClientId=self.cid)
        self.substeps = substeps

    def step_frames(self, bodies, states, forces, contacts):
        out = np.empty_like(states)
        cid, uid = self.cid, self.uid
        for i, (s, f, c) in enumerate(zip(states, forces, contacts)):
            pybullet.resetBasePositionAndOrientation(uid, s[0:3].tolist(), s[3:7].tolist(), cid)
            pybullet.resetBaseVelocity(uid, s[7:10].tolist(), s[10:13].tolist(), cid)
            for _ in range(self.substeps):
                pos, quat = pybullet.getBasePositionAndOrientation(uid, cid)
                rot = np.reshape(pybullet.getMatrixFromQuaternion(quat), (3, 3))
                tau = np.cross(c @ rot.T, f).sum(0)
                pybullet.applyExternalForce(uid, -1, f.sum(0).tolist(), pos, pybullet.WORLD_FRAME, cid)
                pybullet.applyExternalTorque(uid, -1, tau.tolist(), pybullet.WORLD_FRAME, cid)
                pybullet.stepSimulation(cid)
            pos, quat = pybullet.getBasePositionAndOrientation(uid, cid)
            lin, ang = pybullet.getBaseVelocity(uid, cid)
            out[i] = pos + quat + lin + ang
        out[:, 3:7] *= np.where((out[:, 3:7] * states[:, 3:7]).sum(1) < 0, -1.0, 1.0)[:, None]
        return out


def test_batched_fd_jacobians_equal_the_naive_loop(box):
    """The backend's precomputed per-frame torque coefficients (one flat row per frame) give the same
    central-difference Jacobians, on many frames in one call, as the naive per-substep numpy loop."""
    from forceopt.sim import BodyBatch
    from forceopt.sim.finite_diff import fd_frame_jacobians

    gen, cfg, n = rng(11), SimConfig(), 6
    scs = [random_scenario(box, 1, gen) for _ in range(n)]
    args = (np.stack([s.state0 for s in scs]), np.stack([s.forces[0] for s in scs]),
            np.stack([s.contacts for s in scs]))
    bodies = BodyBatch.from_objects([box] * n, cfg)
    fast = fd_frame_jacobians(make_simulator("pybullet"), bodies, *args)
    naive_sim = _NaivePyBullet(box, cfg.substeps, cfg.dt, cfg.effective_gravity())
    try:
        naive = fd_frame_jacobians(naive_sim, bodies, *args)
    finally:
        pybullet.disconnect(naive_sim.cid)
    for block in ("next_state", "d_state", "d_force", "d_contact"):
        diff = np.abs(getattr(fast, block) - getattr(naive, block)).max()
        assert diff <= 1e-12, f"{block}: max |fast − naive| = {diff:.3g}"


def _hard_frames(obj, gen, n=160):
    """Independent frames with ordinary motion, fast spins, states beyond the ±100 clamp and rest."""
    scs = [random_scenario(obj, 1, gen) for _ in range(n)]
    s = np.stack([x.state0 for x in scs])
    f = np.stack([x.forces[0] for x in scs])
    c = np.stack([x.contacts for x in scs])
    s[:30, 10:13] = gen.normal(size=(30, 3)) * 60.0
    s[30:40, 7:13] = gen.normal(size=(10, 6)) * 150.0
    s[40:45, 7:13] = 0.0
    f[40:45] = 0.0
    return s, f, c


def test_independent_frames_leave_the_world_gravity_as_it_was(box):
    """After independent frames the world's gravity is the configured one (other bodies of the client
    and later rollouts rely on it)."""
    from forceopt.sim import BodyBatch
    from forceopt.sim import pybullet_backend as pbb

    sim, cfg = make_simulator("pybullet"), SimConfig()
    s, f, c = _hard_frames(box, rng(15), n=130)
    sim.step_frames(BodyBatch.from_objects([box] * len(s), cfg), s, f, c)
    params = pybullet.getPhysicsEngineParameters(physicsClientId=pbb._world().cid)
    got = [params[f"gravityAcceleration{a}"] for a in "XYZ"]
    assert got == [float(g) for g in cfg.effective_gravity()]
