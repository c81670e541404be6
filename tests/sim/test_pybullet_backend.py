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


def test_reset_readback_replay_is_bit_exact():
    """The first substep's torque uses a numpy replay of Bullet's reset read-back (q -> matrix -> q)
    and of getMatrixFromQuaternion; both must equal PyBullet bit for bit, in every branch of its
    matrix-to-quaternion conversion (trace > 0 and each largest diagonal entry)."""
    from forceopt.sim.pybullet_backend import _bullet_quat_readback, _bullet_rotmat

    q = rng(12).normal(size=(400, 4))
    q[:4] = [[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0.6, 0.8, 0]]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        uid = pybullet.createMultiBody(baseMass=1.0, baseCollisionShapeIndex=-1, physicsClientId=cid)
        read = []
        for qi in q.tolist():
            pybullet.resetBasePositionAndOrientation(uid, [0.0, 0.0, 0.0], qi, cid)
            read.append(pybullet.getBasePositionAndOrientation(uid, cid)[1])
    finally:
        pybullet.disconnect(cid)
    read = np.array(read)
    mats = _bullet_rotmat(q).reshape(-1, 3, 3)
    assert (np.trace(mats, axis1=1, axis2=2) <= 0).sum() > 50  # the non-trace branches are exercised
    assert {int(i) for i in np.argmax(np.diagonal(mats, axis1=1, axis2=2), 1)[np.trace(mats, axis1=1, axis2=2) <= 0]} == {0, 1, 2}
    assert np.array_equal(_bullet_quat_readback(q), read)
    assert np.array_equal(_bullet_rotmat(read), np.array([pybullet.getMatrixFromQuaternion(x) for x in read.tolist()]))


def _read_back_loop(sim, bodies, s, f, c):
    """The same independent frames through the loop that reads Bullet's pose before every substep."""
    from forceopt.sim.compat import prepare_contacts
    from forceopt.sim.pybullet_backend import PyBulletSimulator
    from forceopt.sim.validate import check_state

    ff, cc = prepare_contacts(bodies, f[:, None], np.broadcast_to(c, f.shape))
    return PyBulletSimulator._run(sim, bodies.objects[0], bodies.dynamics(0), check_state("s", s, 1),
                                  ff[:, 0], cc, chain=False)[0]


def _hard_frames(obj, gen, n=160):
    """Independent frames with ordinary motion, fast spins, states beyond the ±100 clamp and rest (at
    least 128 of them: fewer run the read-back loop)."""
    scs = [random_scenario(obj, 1, gen) for _ in range(n)]
    s = np.stack([x.state0 for x in scs])
    f = np.stack([x.forces[0] for x in scs])
    c = np.stack([x.contacts for x in scs])
    s[:30, 10:13] = gen.normal(size=(30, 3)) * 60.0
    s[30:40, 7:13] = gen.normal(size=(10, 6)) * 150.0
    s[40:45, 7:13] = 0.0
    f[40:45] = 0.0
    return s, f, c


def test_independent_frames_with_predicted_torques_match_the_read_back_loop(box, bunny, monkeypatch):
    """step_frames aims each substep's torque with the replica's predicted rotation instead of a pose
    read: its frames stay within 1e-12 of the read-back loop (SI, compat without float32 lever arms,
    impulse), and no frame needed the rerun (so the benchmark measures the fast path)."""
    from forceopt.sim import BodyBatch, CompatConfig
    from forceopt.sim import pybullet_backend as pbb

    reruns = []
    real_run = pbb.PyBulletSimulator._run

    def spy(self, *args, **kw):
        reruns.append(len(args[2]))
        return real_run(self, *args, **kw)

    sim, gen = make_simulator("pybullet"), rng(13)
    damping = CompatConfig(impulse=False, mass_override=None, gravity=None, force_multiplier=1.0,
                           float32=False, snap_to_vertices=False, bullet_inertia=False)
    for cfg in (SimConfig(), SimConfig(compat=damping), SimConfig(compat=CompatConfig(float32=False))):
        for obj in (box, bunny):
            s, f, c = _hard_frames(obj, gen)
            bodies = BodyBatch.from_objects([obj] * len(s), cfg)
            monkeypatch.setattr(pbb.PyBulletSimulator, "_run", spy)
            fast = sim.step_frames(bodies, s, f, c)
            monkeypatch.undo()
            assert reruns == [], f"{obj.name}: {sum(reruns)} frames rerun"
            assert np.abs(fast[30:40, 7:13]).max() <= 100.0  # the clamp acted
            # |ω| up to ~100 rad/s: 1e-12 is a few hundred ulps of such a state, far below 1e-9
            assert_states_close(fast, _read_back_loop(sim, bodies, s, f, c), atol=1e-12)


def test_frames_off_the_prediction_are_rerun_with_pose_reads(bunny, monkeypatch):
    """A frame whose predicted end orientation misses Bullet's by more than the tolerance is rerun by
    the read-back loop: with a negative tolerance every frame is, and the result is that loop's."""
    from forceopt.sim import BodyBatch
    from forceopt.sim import pybullet_backend as pbb

    sim = make_simulator("pybullet")
    s, f, c = _hard_frames(bunny, rng(14), n=130)
    bodies = BodyBatch.from_objects([bunny] * len(s), SimConfig())
    monkeypatch.setattr(pbb, "_PREDICTION_TOL", -1.0)
    assert_states_close(sim.step_frames(bodies, s, f, c), _read_back_loop(sim, bodies, s, f, c), atol=0.0)


def test_independent_frames_leave_the_world_gravity_as_it_was(box):
    """The net force is folded into the client's gravity frame by frame; afterwards the world's gravity
    is the configured one again (other bodies of the client and later rollouts rely on it)."""
    from forceopt.sim import BodyBatch
    from forceopt.sim import pybullet_backend as pbb

    sim, cfg = make_simulator("pybullet"), SimConfig()
    s, f, c = _hard_frames(box, rng(15), n=130)
    sim.step_frames(BodyBatch.from_objects([box] * len(s), cfg), s, f, c)
    params = pybullet.getPhysicsEngineParameters(physicsClientId=pbb._world().cid)
    got = [params[f"gravityAcceleration{a}"] for a in "XYZ"]
    assert got == [float(g) for g in cfg.effective_gravity()]
