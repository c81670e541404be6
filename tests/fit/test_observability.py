"""What keypoints can and cannot tell a fit with free per-frame forces (DESIGN.md §7), in physics."""

from __future__ import annotations

import numpy as np

from forceopt.sim import SimConfig, make_simulator
from tests.common import assert_states_close
from tests.fit.synthetic import make_sequence


def test_the_initial_velocity_is_not_observable_with_free_per_frame_forces():
    """Change v0 by δ and every frame's force by Δa_t·m (spread so that it adds no torque): with
    c = (n+1)/(2n) from n semi-implicit substeps, Δa_t = −δ_t/(c·Δt) keeps frame t+1's position and
    leaves a velocity offset δ_{t+1} = δ_t·(1 − 1/c). Every frame's pose is then unchanged — a
    3-dof family of (v0, forces) fits the keypoints equally (ω0 has the rotational analogue, which
    torques absorb the same way), which only a prior can decide (``--fit-velocity``)."""
    seq = make_sequence(3)
    obj, cfg = seq.object, SimConfig()
    sim = make_simulator("pybullet")
    n, dt = cfg.substeps, 1.0 / cfg.fps
    c = (n + 1) / (2 * n)
    # finger weights w (Σ w = 1, Σ w_i c_i = 0): a force spread this way has no torque about the COM
    A = np.vstack([np.ones(5), seq.contacts.T])
    w = np.linalg.lstsq(A, np.array([1.0, 0.0, 0.0, 0.0]), rcond=None)[0]
    assert np.allclose(A @ w, [1, 0, 0, 0])

    delta = np.array([0.05, -0.03, 0.02])  # m/s
    forces = seq.gt_forces.copy()
    offset = delta.copy()
    for t in range(len(forces)):
        da = -offset / (c * dt)
        forces[t] += obj.mass * da[None, :] * w[:, None]
        offset = offset * (1 - 1 / c)
    s0 = seq.gt_states[0].copy()
    s0_shifted = s0.copy()
    s0_shifted[7:10] += delta
    ref = sim.rollout_object(obj, s0, seq.gt_forces, seq.contacts, cfg)
    alt = sim.rollout_object(obj, s0_shifted, forces, seq.contacts, cfg)
    assert_states_close(alt[:, :7], ref[:, :7], atol=1e-12, what="every frame's pose")
    assert np.abs(alt[0, 7:10] - ref[0, 7:10]).max() > 0.01  # while the initial velocity differs
