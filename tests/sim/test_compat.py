"""Compatibility mode against its exact closed forms, on every backend, and against the authors'
environment rebuilt from its facts (raw pybullet calls the way their PhysicsEnv makes them)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.sim import CompatConfig, SimConfig
from forceopt.sim.params import resolve_dynamics
from forceopt.sim.scenarios import random_state
from tests.common import assert_close, assert_states_close, quat_sign_aligned, rng


def _impulse_frame(sim, obj, compat, seed=0):
    gen = rng(seed)
    s0 = random_state(gen)
    s0[7:13] = 0.0  # at rest: no damping or gyroscopic term on the impulse substep
    forces = 0.05 * gen.standard_normal((1, 5, 3))
    contacts = np.asarray(obj.mesh.vertices[:5], float)
    cfg = SimConfig(compat=compat)
    return s0, forces, contacts, cfg, sim.rollout_object(obj, s0, forces, contacts, cfg)


def test_impulse_convention_without_damping(sim, box):
    """|g| = 0, no damping, body at rest: the force acts on the first of 8 substeps only, so
    Δv = ΣF·multiplier·dt/m_override exactly (dt = one 240 Hz substep, not the frame), and
    Δω = I_w⁻¹ τ dt with the overridden (mass-scaled) inertia; the position then coasts:
    Δp = 8·dt·Δv."""
    compat = CompatConfig(gravity_magnitude=0.0, damping=0.0, float32=False, bullet_inertia=False)
    s0, forces, contacts, cfg, out = _impulse_frame(sim, box, compat)
    dt, m = cfg.dt, compat.mass_override
    dv = forces[0].sum(0) * compat.force_multiplier * dt / m
    assert_close(out[1, 7:10], dv, atol=1e-14, rtol=1e-12, what="Δv")
    assert_close(out[1, 0:3], s0[0:3] + cfg.substeps * dt * dv, atol=1e-14, what="Δp")
    rot = Rotation.from_quat(s0[3:7]).as_matrix()
    tau = np.cross(contacts @ rot.T, forces[0] * compat.force_multiplier).sum(0)
    inertia_w = rot @ resolve_dynamics(box, cfg).inertia @ rot.T
    dw = np.linalg.solve(inertia_w, tau) * dt
    # After the impulse ω precesses (torque-free), so Δω is checked on a one-substep frame.
    cfg1 = SimConfig(fps=240, sim_hz=240, gravity=cfg.gravity, compat=compat)
    out1 = sim.rollout_object(box, s0, forces, contacts, cfg1)
    assert_close(out1[1, 10:13], dw, atol=1e-12, rtol=1e-10, what="Δω")
    assert np.abs(dw).max() > 1e-3


def test_impulse_convention_with_bullet_damping(sim, cylinder):
    """Damping on (c = 0.04): after the impulse, each substep applies v ← v − c(1 + |v|)v·dt (the
    body starts at rest, so the impulse substep itself is undamped). Iterating that map
    7 times is the exact discrete answer."""
    compat = CompatConfig(gravity_magnitude=0.0, float32=False, snap_to_vertices=False)
    s0, forces, _, cfg, out = _impulse_frame(sim, cylinder, compat, seed=1)
    dt, c = cfg.dt, compat.damping
    v = forces[0].sum(0) * compat.force_multiplier * dt / compat.mass_override
    p = s0[0:3] + v * dt
    for _ in range(cfg.substeps - 1):
        v = v - c * (1 + np.linalg.norm(v)) * v * dt
        p = p + v * dt
    assert_close(out[1, 7:10], v, atol=1e-14, rtol=1e-12, what="damped v")
    assert_close(out[1, 0:3], p, atol=1e-14, what="damped p")


def test_compat_gravity_is_the_authors_float32_vector(sim, box):
    """Their env sets gravity to the float32 camera direction (|g| = 1.0000128, not renormalised): a
    body at rest with no force falls with v = g_f32 · frame time (damping off here)."""
    compat = CompatConfig(damping=0.0)
    cfg = SimConfig(compat=compat)
    s0 = random_state(rng(2))
    s0[7:13] = 0.0
    out = sim.rollout_object(box, s0, np.zeros((1, 5, 3)), np.zeros((5, 3)), cfg)
    g32 = np.array([-0.1397, 0.8652, -0.4816], dtype=np.float32).astype(float)
    assert abs(np.linalg.norm(g32) - 1.0000128) < 1e-7
    assert_close(out[1, 7:10], g32 / cfg.fps, atol=1e-15)
    rescaled = SimConfig(compat=CompatConfig(damping=0.0, gravity_magnitude=1.0, float32=False))
    out = sim.rollout_object(box, s0, np.zeros((1, 5, 3)), np.zeros((5, 3)), rescaled)
    g = np.array([-0.1397, 0.8652, -0.4816])
    assert_close(out[1, 7:10], g / np.linalg.norm(g) / cfg.fps, atol=1e-14)


# ------------------------------------------------------------------ the authors' environment
def _authors_rollout(obj, state0, forces, contacts, n_frames):
    """The authors' PhysicsEnv rebuilt from its facts with raw pybullet calls (nothing of forceopt.sim):
    a btMultiBody with the object's convex collision mesh (Bullet computes the inertia), mass set to
    0.02 afterwards, damping left at Bullet's default, gravity = their float32 constant, 240 Hz; per
    frame the state is read back into float32, every contact snapped to its nearest collision vertex
    (fingers > 1 m away dropped), turned into a float32 world point R_f32(q)·v + x, and the force ×4
    applied there in the world frame on the first substep only; then 8 steps."""
    import pybullet

    verts = np.asarray(obj.mesh.convex_hull.vertices, float)
    verts32 = verts.astype(np.float32)  # their torch copy of the vertices; Bullet reads the file in double
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        col = pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=verts.tolist(), physicsClientId=cid)
        uid = pybullet.createMultiBody(baseMass=float(obj.mass), baseCollisionShapeIndex=col, physicsClientId=cid)
        pybullet.changeDynamics(uid, -1, mass=0.02, physicsClientId=cid)
        g32 = np.array([-0.1397, 0.8652, -0.4816], dtype=np.float32)
        pybullet.setGravity(*(float(x) for x in g32), physicsClientId=cid)
        pybullet.setTimeStep(1 / 240.0, physicsClientId=cid)
        pybullet.resetBasePositionAndOrientation(uid, state0[0:3].tolist(), state0[3:7].tolist(), physicsClientId=cid)
        pybullet.resetBaseVelocity(uid, state0[7:10].tolist(), state0[10:13].tolist(), physicsClientId=cid)
        # snapping, in float32 as their torch code does
        d = np.linalg.norm(verts32[None] - contacts.astype(np.float32)[:, None], axis=-1)
        idx = d.argmin(1)
        keep = d[np.arange(len(idx)), idx] <= 1.0
        lever_obj = verts32[idx]
        rows = [state0]
        for t in range(n_frames):
            pos, quat = pybullet.getBasePositionAndOrientation(uid, physicsClientId=cid)
            x, y, z, w = np.asarray(quat, dtype=np.float32)
            one, two = np.float32(1), np.float32(2)
            r32 = np.array([[one - two * (y * y + z * z), two * (x * y - z * w), two * (x * z + y * w)],
                            [two * (x * y + z * w), one - two * (x * x + z * z), two * (y * z - x * w)],
                            [two * (x * z - y * w), two * (y * z + x * w), one - two * (x * x + y * y)]],
                           dtype=np.float32)
            world32 = lever_obj @ r32.T + np.asarray(pos, dtype=np.float32)
            for k in range(len(idx)):
                if keep[k]:
                    f = (forces[t, k].astype(np.float32) * np.float32(4.0)).astype(float)
                    pybullet.applyExternalForce(uid, -1, f.tolist(), world32[k].astype(float).tolist(),
                                                pybullet.WORLD_FRAME, physicsClientId=cid)
            for _ in range(8):
                pybullet.stepSimulation(physicsClientId=cid)
            pos, quat = pybullet.getBasePositionAndOrientation(uid, physicsClientId=cid)
            lin, ang = pybullet.getBaseVelocity(uid, physicsClientId=cid)
            rows.append(np.concatenate([pos, quat, lin, ang]))
        inertia = np.asarray(pybullet.getDynamicsInfo(uid, -1, physicsClientId=cid)[2])
        return np.stack(rows), inertia
    finally:
        pybullet.disconnect(cid)


def test_compat_reproduces_the_authors_environment(sim, box, bunny, record_property):
    """CompatConfig() against the authors' environment rebuilt from its facts: the impulse, float32
    gravity and damping, float32 lever arms, vertex snapping and the drop of a masked finger, and
    Bullet's bounding-box inertia of the collision mesh. The largest state difference is recorded."""
    from forceopt.sim.compat import bullet_convex_inertia, collision_vertices
    from forceopt.sim.params import resolve_dynamics

    cfg = SimConfig(compat=CompatConfig())
    worst = 0.0
    for obj, seed in ((box, 0), (bunny, 1)):
        gen = rng(seed)
        s0 = random_state(gen, v_scale=0.05, w_scale=0.5)
        n = 20
        forces = 0.01 * gen.standard_normal((n, 5, 3))
        # contacts near (not on) the surface, and one masked finger at the authors' -100 mask value
        contacts = np.asarray(obj.mesh.vertices, float)[gen.choice(len(obj.mesh.vertices), 5)]
        contacts = contacts + 0.003 * gen.standard_normal((5, 3))
        contacts[4] = -100.0
        ref, bullet_inertia = _authors_rollout(obj, s0, forces, contacts, n)
        ours_inertia = resolve_dynamics(obj, cfg).inertia
        assert_close(ours_inertia, np.diag(bullet_inertia), rtol=1e-9, what=f"{obj.name} Bullet inertia")
        assert_close(bullet_convex_inertia(collision_vertices(obj), 0.02), np.diag(bullet_inertia), rtol=1e-9)
        out = sim.rollout_object(obj, s0, forces, contacts, cfg)
        assert np.abs(ref[-1, 10:13] - ref[0, 10:13]).max() > 1e-3  # the forces do turn it
        d = np.abs(quat_sign_aligned(out, ref) - ref).max()
        worst = max(worst, float(d))
        assert_states_close(out, ref, atol=1e-9, what=f"{sim.name} {obj.name} vs the authors' env")
        # and every convention matters: switching one off moves the result by far more than that
        for off in (dict(float32=False), dict(snap_to_vertices=False), dict(bullet_inertia=False)):
            alt = sim.rollout_object(obj, s0, forces, contacts, SimConfig(compat=CompatConfig(**off)))
            assert np.abs(quat_sign_aligned(alt, ref) - ref).max() > 10 * max(d, 1e-12), off
    record_property("max_state_diff_vs_authors_env", worst)
    print(f"{sim.name}: largest state difference vs the authors' env {worst:.3e}")
