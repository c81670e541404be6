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
def _offset_box():
    """A box whose mesh origin is not its COM: its URDF has an inertial offset."""
    import trimesh

    from forceopt.objects.rigid import RigidObject

    mesh = trimesh.creation.box(extents=[0.03, 0.012, 0.05])
    mesh.apply_translation([0.004, -0.0015, 0.011])
    return RigidObject.from_mesh("offset_box", mesh, 0.3)


def test_bullet_inertia_of_a_urdf_body_with_an_inertial_offset(box, bunny, tmp_path):
    """Bullet's inertia after ``loadURDF`` and the mass override, from ``getDynamicsInfo``, against
    compat's: a URDF link is a btCompoundShape (1/12, OBJ vertices in float32) grown by 6 margins, and
    by 8 when the inertial origin is off the mesh origin (a second, nested compound). The same few
    double operations on the same float32 vertices: equal to rounding (measured 2e-16)."""
    from forceopt.sim.compat import bullet_convex_inertia, collision_vertices, object_bullet_inertia
    from tests.sim.authors_env import bullet_urdf_inertia, write_urdf_body

    offset_box = _offset_box()
    assert np.all(box.com_in_mesh == 0) and np.abs(offset_box.com_in_mesh).min() > 1e-3
    for obj in (box, bunny, offset_box):
        urdf = write_urdf_body(obj, tmp_path / obj.name)
        for mass in (0.02, float(obj.mass)):
            bullet = bullet_urdf_inertia(urdf, mass)
            assert_close(np.diag(object_bullet_inertia(obj, mass)), bullet, rtol=1e-13,
                         what=f"{obj.name} Bullet URDF inertia, {mass} kg")
        cfg = SimConfig(compat=CompatConfig())
        assert_close(np.diag(resolve_dynamics(obj, cfg).inertia), bullet_urdf_inertia(urdf, 0.02), rtol=1e-13)
        if np.any(obj.com_in_mesh != 0):  # the hull rule (6 margins) is measurably short of it
            hull = np.diag(bullet_convex_inertia(collision_vertices(obj), 0.02))
            assert (1 - hull / bullet_urdf_inertia(urdf, 0.02)).min() > 0.01, obj.name


def test_bullet_inertia_of_a_body_built_from_vertices(bunny):
    """``createMultiBody`` on a GEOM_MESH of the vertices (a btConvexHullShape): 6 margins, Bullet's
    0.08333333, double vertices — ``collision_shape="hull"``."""
    from tests.sim.authors_env import authors_rollout, case

    s0, forces, contacts = case(bunny, 0, n_frames=1)
    _, bullet = authors_rollout(bunny, s0, forces, contacts, 1, body="hull")
    ours = resolve_dynamics(bunny, SimConfig(compat=CompatConfig(collision_shape="hull"))).inertia
    assert_close(np.diag(ours), bullet, rtol=1e-13, what="hull-body inertia")


def test_compat_reproduces_the_authors_environment(sim, box, bunny, record_property):
    """CompatConfig() against the authors' environment rebuilt from its facts
    (:mod:`tests.sim.authors_env`, their URDF loaded): the impulse, float32 gravity and damping, float32
    lever arms, vertex snapping and the drop of a masked finger, and Bullet's inertia of the URDF's
    collision shape. The largest state difference is recorded."""
    from tests.sim.authors_env import authors_rollout

    cfg = SimConfig(compat=CompatConfig())
    worst = 0.0
    for obj, seed in ((box, 0), (bunny, 1), (_offset_box(), 2)):
        gen = rng(seed)
        s0 = random_state(gen, v_scale=0.05, w_scale=0.5)
        n = 20
        forces = 0.01 * gen.standard_normal((n, 5, 3))
        # contacts near (not on) the surface, and one masked finger at the authors' -100 mask value
        contacts = np.asarray(obj.mesh.vertices, float)[gen.choice(len(obj.mesh.vertices), 5)]
        contacts = contacts + 0.003 * gen.standard_normal((5, 3))
        contacts[4] = -100.0
        ref, bullet_inertia = authors_rollout(obj, s0, forces, contacts, n)
        assert_close(np.diag(resolve_dynamics(obj, cfg).inertia), bullet_inertia, rtol=1e-13,
                     what=f"{obj.name} Bullet inertia")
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


def test_compat_matches_the_authors_environment_on_40_cases(sim):
    """The 8 stand-ins at the authors' mesh scale × 5 seeds (:func:`tests.sim.authors_env.the_40_cases`;
    every one has an inertial offset): every state within 1e-6 of their env (p and v matched before;
    ω and q did in none with the hull rule's 6 margins)."""
    from tests.sim.authors_env import MATCH_ATOL, state_difference, the_40_cases

    d = np.array([state_difference(sim, o, s, CompatConfig()) for o, s in the_40_cases()])
    assert (d <= MATCH_ATOL).all(), f"{(d <= MATCH_ATOL).sum()} of {len(d)} within {MATCH_ATOL}; worst {d.max():.2e}"
