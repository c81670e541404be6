"""Physics against closed forms, on every backend (``sim`` is parametrised over all of them).

The integrator is semi-implicit Euler (v first, then p with the new v; DESIGN.md §4), so the exact
discrete solutions are used, not the continuous ones, and tolerances are rounding-level.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forceopt.objects.rigid import RigidObject
from forceopt.sim import SimConfig
from forceopt.sim.scenarios import random_state
from tests.common import assert_close, assert_states_close, rng

T = 30
NO_GRAVITY = SimConfig(gravity=(0.0, 0.0, 0.0))


def _zero_forces(n_frames=T):
    return np.zeros((n_frames, 5, 3))


def _contacts(obj):
    return np.asarray(obj.mesh.vertices[:5], float)


def test_uniform_motion_without_forces_or_gravity(sim, box):
    """No force, no gravity, ω along a principal axis (no gyroscopic torque): p = p0 + v0 t and
    q(t) = exp(ω t) ⊗ q0 — exact for the discrete scheme too (constant v and ω)."""
    s0 = random_state(rng(0))
    r0 = Rotation.from_quat(s0[3:7])
    omega = r0.apply([0.0, 0.0, 2.5])  # the box's z axis (a principal axis), world frame
    s0[10:13] = omega
    out = sim.rollout_object(box, s0, _zero_forces(), _contacts(box), NO_GRAVITY)
    t = np.arange(T + 1) / NO_GRAVITY.fps
    expected = np.tile(s0, (T + 1, 1))
    expected[:, 0:3] = s0[0:3] + t[:, None] * s0[7:10]
    expected[:, 3:7] = (Rotation.from_rotvec(t[:, None] * omega) * r0).as_quat()
    assert_states_close(out, expected, atol=1e-12, what="uniform motion")


def test_gravity_only_is_the_discrete_parabola(sim, cylinder):
    """Gravity only: v_n = v0 + n g dt and p_n = p0 + Σ_{k=1..n} v_k dt
    = p0 + v0 t + ½ g t² + ½ g dt t  (t = n dt; the last term is semi-implicit Euler's offset)."""
    cfg = SimConfig()
    s0 = random_state(rng(1))
    s0[10:13] = 0.0
    out = sim.rollout_object(cylinder, s0, _zero_forces(), _contacts(cylinder), cfg)
    g, dt = np.asarray(cfg.gravity), cfg.dt
    t = np.arange(T + 1)[:, None] / cfg.fps
    assert_close(out[:, 7:10], s0[7:10] + g * t, atol=1e-12, what="velocity")
    assert_close(out[:, 0:3], s0[0:3] + s0[7:10] * t + 0.5 * g * t**2 + 0.5 * g * dt * t, atol=1e-12,
                 what="position")
    # ... and not the continuous parabola: the ½ g dt t offset is resolved.
    assert np.abs(out[-1, 0:3] - (s0[0:3] + s0[7:10] * t[-1] + 0.5 * g * t[-1] ** 2)).max() > 1e-3


def _momentum_energy(obj, states):
    """World angular momentum (N, 3) = R I Rᵀ ω and rotational energy (N,) = ½ ωᵀ R I Rᵀ ω."""
    rot = Rotation.from_quat(states[:, 3:7]).as_matrix()
    inertia_w = rot @ obj.inertia @ rot.transpose(0, 2, 1)
    lw = np.einsum("nij,nj->ni", inertia_w, states[:, 10:13])
    return lw, 0.5 * (lw * states[:, 10:13]).sum(-1)


@pytest.fixture(scope="module")
def asymmetric_box():
    return RigidObject.box("asym", [0.05, 0.1, 0.2], 0.5)  # three distinct principal moments


def test_torque_free_spin_conserves_momentum_to_integrator_accuracy(sim, asymmetric_box):
    """Torque-free asymmetric body: L = I_w ω is constant in the exact dynamics. The explicit
    gyroscopic Euler step conserves it only to first order in dt: its local error is O((|ω| dt)²), so
    over T seconds |ΔL|/|L| = O(|ω|² dt T) (≈ 0.07 here). We check (1) the drift is below that scale,
    and (2) it halves when dt halves — integrator error, not a wrong torque (which would not converge).
    Rotational energy likewise (explicit Euler pumps energy in, by the same order)."""
    s0 = random_state(rng(4), w_scale=0.0)
    s0[10:13] = Rotation.from_quat(s0[3:7]).apply([0.3, 4.0, 0.2])  # near the unstable middle axis
    drifts, edrifts = [], []
    for hz in (240, 480):
        cfg = SimConfig(sim_hz=hz, gravity=(0.0, 0.0, 0.0))
        out = sim.rollout_object(asymmetric_box, s0, _zero_forces(), _contacts(asymmetric_box), cfg)
        lw, energy = _momentum_energy(asymmetric_box, out)
        drifts.append(np.linalg.norm(lw - lw[0], axis=1).max() / np.linalg.norm(lw[0]))
        edrifts.append(np.abs(energy - energy[0]).max() / energy[0])
        assert np.abs(out[-1, 10:13] - out[0, 10:13]).max() > 0.1, "ω must precess (gyroscopic term)"
    scale = np.linalg.norm(s0[10:13]) ** 2 / 240 * T / 30  # |ω|² dt T at 240 Hz
    assert drifts[0] < 0.25 * scale, f"angular momentum drift {drifts[0]:.2e} (scale {scale:.2e})"
    assert edrifts[0] < 0.25 * scale, f"energy drift {edrifts[0]:.2e} (scale {scale:.2e})"
    assert 1.6 < edrifts[0] / edrifts[1] < 2.4, f"energy drift not first order: {edrifts}"
    assert 1.6 < drifts[0] / drifts[1] < 2.4, f"momentum drift not first order: {drifts}"
    print(f"{sim.name} at 240, 480 Hz: |ΔL|/|L| = {drifts[0]:.3e}, {drifts[1]:.3e}; "
          f"ΔE/E = {edrifts[0]:.3e}, {edrifts[1]:.3e}")


def test_internal_squeeze_turns_with_the_body_and_changes_the_motion(sim, box):
    """Two opposite fingers squeezing along the line through their contacts: zero net force and zero
    torque at the frame's start. The lever arms turn with the body during the frame while the
    world-frame forces are held (DESIGN.md §3-4), so the squeeze adds a torque that grows linearly
    over the substeps: ΔL ≈ −2f (ω × a) × â · dt² Σ_k k, a = R c₁ (to first order in ω·dt). Without
    rotation it changes nothing. This is why a fit's net torque depends on the unobservable split."""
    cfg = SimConfig(gravity=(0.0, 0.0, 0.0))
    s0 = random_state(rng(5))
    R = Rotation.from_quat(s0[3:7])
    contacts = np.zeros((5, 3))
    contacts[0], contacts[1] = [0.06, 0.0, 0.0], [-0.06, 0.0, 0.0]  # on the box's ±x faces
    a = R.apply(contacts[0])
    a_hat = a / np.linalg.norm(a)

    def omega_change(omega, f):
        s = s0.copy()
        s[10:13] = omega
        forces = np.zeros((1, 5, 3))
        forces[0, 0], forces[0, 1] = -f * a_hat, f * a_hat  # both push inwards
        squeezed = sim.rollout_object(box, s, forces, contacts, cfg)[-1]
        free = sim.rollout_object(box, s, np.zeros((1, 5, 3)), contacts, cfg)[-1]
        assert_close(squeezed[7:10], free[7:10], atol=1e-12, what="net force of the squeeze")
        return squeezed[10:13] - free[10:13]

    assert np.abs(omega_change(np.zeros(3), 5.0)).max() < 1e-12
    omega = R.apply([0.0, 1.5, 0.0])  # perpendicular to the squeeze axis
    d = omega_change(omega, 5.0)
    n = cfg.substeps
    dL = -2 * 5.0 * np.cross(np.cross(omega, a), a_hat) * cfg.dt**2 * (n * (n - 1) / 2)
    I_w = R.as_matrix() @ box.inertia @ R.as_matrix().T
    assert_close(d, np.linalg.solve(I_w, dL), rtol=0.05, atol=0.0, what="squeeze-induced Δω")
    assert_close(omega_change(2 * omega, 5.0), 2 * d, rtol=0.05, atol=0.0, what="linear in ω")
    assert_close(omega_change(omega, 10.0), 2 * d, rtol=0.05, atol=0.0, what="linear in f")


def test_body_frame_squeeze_is_an_exact_null_space(sim, box):
    """Held in the body frame (force_frame="body", PyBullet's LINK_FRAME), the same squeeze turns with
    the body: zero net force and zero torque on every substep, so the motion is exactly the free one
    — the frame-start wrench is all the motion can reveal, and all it needs."""
    cfg = SimConfig(gravity=(0.0, 0.0, 0.0), force_frame="body")
    s0 = random_state(rng(5))
    R = Rotation.from_quat(s0[3:7])
    s0[10:13] = R.apply([0.0, 1.5, 0.0])
    contacts = np.zeros((5, 3))
    contacts[0], contacts[1] = [0.06, 0.0, 0.0], [-0.06, 0.0, 0.0]
    a_hat = R.apply([1.0, 0.0, 0.0])
    forces = np.zeros((3, 5, 3))
    forces[:, 0], forces[:, 1] = -5.0 * a_hat, 5.0 * a_hat  # world vectors at the first frame's start
    squeezed = sim.rollout_object(box, s0, forces[:1], contacts, cfg)
    free = sim.rollout_object(box, s0, np.zeros((1, 5, 3)), contacts, cfg)
    assert_states_close(squeezed, free, atol=1e-12, what="body-frame squeeze")
    # a net force held in the body frame turns with it: after a frame its world direction has moved
    push = np.zeros((1, 5, 3))
    push[0, 0] = [0.0, 0.0, 1.0]
    v_world = sim.rollout_object(box, s0, push, contacts, SimConfig(gravity=(0.0, 0.0, 0.0)))[1, 7:10]
    v_body = sim.rollout_object(box, s0, push, contacts, cfg)[1, 7:10]
    assert np.abs(v_world - v_body).max() > 1e-5
