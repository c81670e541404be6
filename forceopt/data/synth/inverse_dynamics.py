"""Inverse dynamics of a grasped object: the fingertip forces that make the simulator follow a target.

Frame by frame, from the simulated state s_t, the *net wrench* W_t = [F; τ about the COM] (world
frame) is found by a damped Newton iteration such that one video frame of simulation (the same
integrator as the ground truth: the simulator's own chained ``rollout``) lands on the target pose and
velocity of frame t+1, in the least-squares sense of

    ‖p' − p*‖² + (λT)²‖v' − v*‖² + ‖log(R' R*ᵀ)‖² + (λT)²‖ω' − ω*‖²       (T = frame duration).

Weighing the velocities (λ = ``velocity_weight``) avoids the ringing of a pure dead-beat pose target.
Inside the iteration W is shared over the contacts by the friction-cone SOCP
(:class:`forceopt.wrench.WrenchDistributor`) with a grip (squeeze) target; the forces are then snapped
onto their cones (:func:`forceopt.wrench.project_to_cone`) and simulated with the contact points fixed
on the body, so the torque they exert changes over the substeps as the body turns. The Newton step
uses the constant-wrench Jacobian of the integrator (exact for the force, approximate for the torque),
which converges in a few iterations. The loop is closed on the simulated state, so small tracking
errors are corrected instead of accumulated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.data.synth.grasps import Grasp
from forceopt.data.synth.motions import Trajectory
from forceopt.objects.rigid import RigidObject
from forceopt.sim.base import SimConfig
from forceopt.wrench import WrenchDistributor, project_to_cone


@dataclass(frozen=True)
class TrackingLimits:
    """When to give a recording up: a grasp that needs larger forces, or a motion the closed loop
    cannot follow (fast unstable modes: a strong squeeze on a body with a small moment of inertia
    diverges within one frame), is not a plausible hand-held interaction.

    Attributes:
        max_force: N, largest fingertip force.
        max_position_error: m.   max_rotation_error: rad (distance to the target pose).
    """

    max_force: float = np.inf
    max_position_error: float = np.inf
    max_rotation_error: float = np.inf


@dataclass(frozen=True)
class Tracking:
    """Result of :func:`track` over a recording of N frames.

    Attributes:
        forces: (N-1, 5, 3) world frame, N — pushing, inside the cones.
        states: (N, 13) the simulated states of the loop.
        exact: (N-1,) bool, the SOCP reproduced the requested wrench in that frame.
        position_error: (N,) ‖p − p*‖ to the target, m.  rotation_error: (N,) rad.
        failed_at: first frame that broke the :class:`TrackingLimits` (arrays end there), or None.
    """

    forces: np.ndarray
    states: np.ndarray
    exact: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    failed_at: int | None = None

    @property
    def ok(self) -> bool:
        """Every frame reproduced its wrench and stayed within the limits."""
        return self.failed_at is None and bool(self.exact.all())


def state_from_target(traj: Trajectory, i: int = 0) -> np.ndarray:
    """(13,) the state at the target's frame i: [p, q, v, ω]."""
    return np.concatenate([traj.positions[i], traj.quats[i], traj.velocities[i], traj.omegas[i]])


def track(obj: RigidObject, grasp: Grasp, traj: Trajectory, grip: np.ndarray, simulator,
          config: SimConfig, distributor: WrenchDistributor, iterations: int = 4,
          velocity_weight: float = 1.0, tol: float = 1e-6,
          limits: TrackingLimits = TrackingLimits()) -> Tracking:
    """Forces that make ``simulator`` follow ``traj`` holding ``obj`` with ``grasp``.

    Args:
        grip: (N-1, 5) target normal force per finger and frame, N.
        simulator: a backend with ``rollout(obj, state0 (13,), forces (T, K, 3), contacts (K, 3), config)``.
        distributor: the compiled SOCP (its μ and minimum normal force apply).
        iterations: at most this many SOCP + rollout evaluations per frame.
        tol: stop a frame's iteration when the next correction would change the pose by less (m, rad).
        limits: stop early (``failed_at``) when a frame breaks them.
    """
    n_frames = len(traj.positions)
    n_sub, dt = config.substeps, config.dt
    T = n_sub * dt
    c_p = dt * dt * n_sub * (n_sub + 1) / 2.0  # ∂p/∂a of n semi-implicit Euler substeps
    lam2 = (velocity_weight * T) ** 2
    gain = 1.0 / (c_p * c_p + lam2 * T * T)
    g = np.asarray(config.effective_gravity(), float)
    m = float(obj.mass)

    states = np.empty((n_frames, 13))
    states[0] = state_from_target(traj, 0)
    forces = np.empty((n_frames - 1, len(grasp.contacts), 3))
    exact = np.empty(n_frames - 1, bool)
    for t in range(n_frames - 1):
        s = states[t]
        R = Rotation.from_quat(s[3:7])
        I_w = R.as_matrix() @ obj.inertia @ R.as_matrix().T
        lever, normals = R.apply(grasp.contacts), R.apply(grasp.normals)
        p_star, v_star = traj.positions[t + 1], traj.velocities[t + 1]
        R_star, w_star = Rotation.from_quat(traj.quats[t + 1]), traj.omegas[t + 1]
        # feed-forward guess: the average acceleration the targets ask for
        F = m * ((v_star - s[7:10]) / T - g)
        tau = I_w @ ((w_star - s[10:13]) / T) + np.cross(s[10:13], I_w @ s[10:13])
        for k in range(iterations):
            sol = distributor.solve(np.concatenate([F, tau]), lever, normals, grip[t])
            forces[t] = project_to_cone(sol.forces[0], normals, distributor.mu, distributor.min_normal)
            # The whole prefix is re-simulated as ONE chained rollout (O(N²) frames, ~1 s for 150
            # frames): resetting Bullet from a read-back state changes it by ~1e-16, and squeezed
            # contacts with world-fixed forces are unstable (growth ~ exp(t·sqrt(d·f/I))), so only
            # the chained rollout itself reproduces the ground truth bit for bit over a recording.
            nxt = simulator.rollout_object(obj, states[0], forces[:t + 1], grasp.contacts, config)[-1]
            if k == iterations - 1:
                break
            e_p, e_v = nxt[0:3] - p_star, nxt[7:10] - v_star
            e_r = (Rotation.from_quat(nxt[3:7]) * R_star.inv()).as_rotvec()
            e_w = nxt[10:13] - w_star
            dF = -m * gain * (c_p * e_p + lam2 * T * e_v)
            d_alpha = -gain * (c_p * e_r + lam2 * T * e_w)  # angular-acceleration correction
            # stop once the next correction would move the pose by less than ``tol`` (m, rad)
            if c_p * max(np.linalg.norm(dF) / m, np.linalg.norm(d_alpha)) < tol:
                break
            F, tau = F + dF, tau + I_w @ d_alpha
        states[t + 1], exact[t] = nxt, sol.feasible
        if (np.linalg.norm(forces[t], axis=1).max() > limits.max_force
                or np.linalg.norm(nxt[0:3] - p_star) > limits.max_position_error
                or (Rotation.from_quat(nxt[3:7]) * R_star.inv()).magnitude() > limits.max_rotation_error):
            return _result(forces[:t + 1], states[:t + 2], exact[:t + 1], traj, failed_at=t + 1)
    return _result(forces, states, exact, traj)


def _result(forces, states, exact, traj: Trajectory, failed_at: int | None = None) -> Tracking:
    n = len(states)
    pos_err = np.linalg.norm(states[:, 0:3] - traj.positions[:n], axis=1)
    rot_err = (Rotation.from_quat(states[:, 3:7]) * Rotation.from_quat(traj.quats[:n]).inv()).magnitude()
    return Tracking(forces, states, exact, pos_err, rot_err, failed_at)


def sample_grip(n_transitions: int, fps: int, grip_range: tuple[float, float], variation: float,
                rng: np.random.Generator) -> np.ndarray:
    """(n_transitions, 5) target normal forces, N: a per-recording squeeze level drawn from
    ``grip_range``, slowly varying per finger (±``variation``, 0.2–1 Hz); the thumb opposes the four
    fingers, so its target is their sum."""
    level = rng.uniform(*grip_range)
    t = np.arange(n_transitions) / fps
    freq = rng.uniform(0.2, 1.0, 4)
    phase = rng.uniform(0, 2 * np.pi, 4)
    fingers = level * (1.0 + variation * np.sin(2 * np.pi * freq * t[:, None] + phase))
    return np.hstack([fingers.sum(axis=1, keepdims=True), fingers])
