"""Compatibility mode (the authors' conventions) against its exact closed form, on every backend."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.sim import CompatConfig, SimConfig
from forceopt.sim.params import resolve_dynamics
from forceopt.sim.scenarios import random_state
from tests.common import assert_close, rng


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
    compat = CompatConfig(gravity_magnitude=0.0, damping=0.0)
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
    compat = CompatConfig(gravity_magnitude=0.0)
    s0, forces, _, cfg, out = _impulse_frame(sim, cylinder, compat, seed=1)
    dt, c = cfg.dt, compat.damping
    v = forces[0].sum(0) * compat.force_multiplier * dt / compat.mass_override
    p = s0[0:3] + v * dt
    for _ in range(cfg.substeps - 1):
        v = v - c * (1 + np.linalg.norm(v)) * v * dt
        p = p + v * dt
    assert_close(out[1, 7:10], v, atol=1e-14, rtol=1e-12, what="damped v")
    assert_close(out[1, 0:3], p, atol=1e-14, what="damped p")


def test_compat_gravity_is_rescaled(sim, box):
    """|g| = 1 keeps the direction: a body at rest with no force falls with v = g_unit · frame time."""
    compat = CompatConfig(damping=0.0)
    cfg = SimConfig(compat=compat)
    s0 = random_state(rng(2))
    s0[7:13] = 0.0
    out = sim.rollout_object(box, s0, np.zeros((1, 5, 3)), np.zeros((5, 3)), cfg)
    g = np.asarray(cfg.gravity)
    assert_close(out[1, 7:10], g / np.linalg.norm(g) / cfg.fps, atol=1e-14)
