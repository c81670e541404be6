"""The clip's initial velocity from annotated poses: exact for the integrator under a constant force."""

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.data.clips import state0_from_poses
from forceopt.objects import RigidObject
from forceopt.sim import SimConfig, make_simulator
from tests.common import assert_close


def test_constant_force_velocity_is_exact_under_pybullet():
    """PyBullet rollout under a constant force through the COM (plus gravity): the three-pose estimate
    recovers v0 to rounding, where a first-order difference is off by about a·Δ/2."""
    obj = RigidObject.box("box", [0.1, 0.06, 0.04], 0.4)
    gen = np.random.default_rng(3)
    state0 = np.concatenate([[0.02, -0.01, 0.7], Rotation.random(random_state=4).as_quat(),
                             gen.normal(0, 0.2, 3), np.zeros(3)])
    forces = np.repeat(gen.normal(0, 1.0, (1, 5, 3)), 4, axis=0)  # constant over the frames
    states = make_simulator("pybullet").rollout_object(obj, state0, forces, np.zeros((5, 3)), SimConfig())
    est = state0_from_poses(states[:3, :7], fps=30)
    assert_close(est[7:10], state0[7:10], atol=1e-9, what="v0")
    assert_close(est[10:13], np.zeros(3), atol=1e-9, what="ω0")
    first_order = (states[1, :3] - states[0, :3]) * 30
    assert np.abs(first_order - state0[7:10]).max() > 1e-3  # the old estimate was visibly biased


def test_constant_angular_acceleration_about_a_fixed_axis_is_exact():
    """Poses built with the integrator's discrete rotation (ω_j = ω0 + α·j·dt, θ_m = Σ ω_j·dt)."""
    n, fps = 8, 30
    dt = 1.0 / (n * fps)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    w0, alpha = 1.3, -4.0
    R0 = Rotation.from_rotvec([0.3, 0.1, -0.2])
    poses = []
    for k in range(3):
        m = k * n
        theta = w0 * m * dt + alpha * dt * dt * m * (m + 1) / 2
        q = (Rotation.from_rotvec(theta * axis) * R0).as_quat()
        poses.append(np.concatenate([[0.0, 0.0, 0.8], q]))
    est = state0_from_poses(np.array(poses), fps=fps, substeps=n)
    assert_close(est[10:13], w0 * axis, atol=1e-9, what="ω0")
    assert_close(est[7:10], np.zeros(3), atol=1e-12, what="v0")


def test_two_poses_fall_back_to_first_order_difference():
    poses = np.array([[0, 0, 0.8, 0, 0, 0, 1], [0.01, 0, 0.8, 0, 0, 0, 1]], float)
    assert_close(state0_from_poses(poses, fps=30)[7:10], [0.3, 0.0, 0.0], atol=1e-12)


def test_linearly_varying_force_velocity_is_exact_from_four_poses():
    """Displacements built with the integrator's own per-frame rule (d_j = Δ·v_j + c·Δ²·a_j,
    a_j = a + j·b): four poses recover v0 to rounding, three (constant force) do not."""
    n, fps = 8, 30
    delta, c = 1.0 / fps, (n + 1) / (2 * n)
    v0, a, b = np.array([0.2, -0.1, 0.05]), np.array([1.0, 3.0, -2.0]), np.array([4.0, -6.0, 1.0])
    p = [np.array([0.0, 0.0, 0.7])]
    v = v0.copy()
    for j in range(3):
        aj = a + j * b
        p.append(p[-1] + delta * v + c * delta ** 2 * aj)
        v = v + delta * aj
    q = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    poses = np.hstack([np.array(p), q])
    assert_close(state0_from_poses(poses, fps=fps, substeps=n)[7:10], v0, atol=1e-10)
    assert np.abs(state0_from_poses(poses[:3], fps=fps, substeps=n)[7:10] - v0).max() > 1e-3


def test_an_absurd_spin_from_noisy_poses_is_bounded():
    """Pose noise of a few degrees per frame looks like ~100 rad/s to a higher-order difference: the
    estimate falls back to lower orders and is clipped to a hand's range."""
    from forceopt.data.clips import OMEGA_MAX

    rots = Rotation.from_rotvec([[0, 0, 0], [0.9, 0, 0], [-0.9, 0.1, 0], [1.2, 0, 0.3]])
    poses = np.hstack([np.tile([0.0, 0.0, 0.7], (4, 1)), rots.as_quat()])
    w = state0_from_poses(poses, fps=30)[10:13]
    assert np.isfinite(w).all() and np.linalg.norm(w) <= OMEGA_MAX + 1e-9
