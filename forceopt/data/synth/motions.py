"""Target motions: smooth SE(3) trajectories of everyday kinds, in front of the camera.

Each :class:`Motion` is a closed-form pose over time t ∈ [0, duration] (s), world (camera) frame:
    p(t) = p0 + direction·amplitude·P(τ) + up·lift·B(τ)
    R(t) = exp(axis·angle·Q(τ)) · R0                      (world-frame rotation about the COM)
with τ = t / duration, the min-jerk ramp s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and the bump B(τ) = sin²(πτ). The kind
fixes the profiles P, Q:
    lift_place  P = s, Q = s     lift by ``lift``, put down displaced, turning a little;
    tilt_pour   P = s, Q = B     tilt about a horizontal axis and back (pouring);
    rotate      P = s, Q = s     turn in the hand about a random axis, barely moving;
    shake       P = Q = sin(2π f t + φ)·B   oscillate at f Hz;
    slide       P = s, Q = s     move horizontally (perpendicular to gravity), yawing about ``up``.
Every profile starts and ends at rest except shake (whose envelope B starts it at rest). Peak speeds are
capped (``MAX_SPEED``, ``MAX_TURN_RATE``), so short recordings move less rather than faster. These are the
*targets* of the inverse dynamics; the simulated ground truth follows them approximately.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.geometry.camera import Camera
from forceopt.geometry.projection import pose_to_keypoints_px
from forceopt.objects.rigid import RigidObject

_FD_STEP = 1e-4  # s, central difference for the target velocities (profiles are analytic and smooth)
IMAGE_MARGIN = 0.08  # keep keypoints this fraction of the image away from its border when placing


@dataclass(frozen=True)
class Trajectory:
    """Target poses and velocities at the video frames (N frames), world frame.

    Attributes:
        positions: (N, 3) COM, m.   quats: (N, 4) XYZW.
        velocities: (N, 3) m/s.     omegas: (N, 3) rad/s, world frame.
    """

    positions: np.ndarray
    quats: np.ndarray
    velocities: np.ndarray
    omegas: np.ndarray

    @property
    def poses(self) -> np.ndarray:
        """(N, 7) [p, q(xyzw)]."""
        return np.hstack([self.positions, self.quats])


def _ramp(tau):
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _bump(tau):
    return np.sin(np.pi * tau) ** 2


@dataclass(frozen=True)
class Motion:
    """One target motion (see the module docstring); vectors are world frame, units m, rad, s, Hz."""

    kind: str
    duration: float
    p0: np.ndarray
    q0: np.ndarray
    up: np.ndarray
    direction: np.ndarray
    amplitude: float
    lift: float
    axis: np.ndarray
    angle: float
    freq: float = 0.0
    phase: float = 0.0

    def _profiles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = np.clip(t / self.duration, 0.0, 1.0)
        if self.kind == "shake":
            env = _bump(tau)
            return np.sin(2 * np.pi * self.freq * t) * env, np.sin(2 * np.pi * self.freq * t + self.phase) * env
        if self.kind == "tilt_pour":
            return _ramp(tau), _bump(tau)
        return _ramp(tau), _ramp(tau)

    def pose(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions (M, 3) m and quaternions (M, 4) XYZW at times t (M,) s."""
        t = np.atleast_1d(np.asarray(t, float))
        P, Q = self._profiles(t)
        tau = np.clip(t / self.duration, 0.0, 1.0)
        pos = self.p0 + np.outer(P * self.amplitude, self.direction) + np.outer(_bump(tau) * self.lift, self.up)
        rot = Rotation.from_rotvec(np.outer(Q * self.angle, self.axis)) * Rotation.from_quat(self.q0)
        return pos, rot.as_quat()

    def trajectory(self, n_frames: int, fps: int) -> Trajectory:
        """Targets at the frame times i / fps, i < n_frames, velocities by central differences."""
        t = np.arange(n_frames) / fps
        pos, quat = self.pose(t)
        pp, qp = self.pose(t + _FD_STEP)
        pm, qm = self.pose(t - _FD_STEP)
        vel = (pp - pm) / (2 * _FD_STEP)
        omega = (Rotation.from_quat(qp) * Rotation.from_quat(qm).inv()).as_rotvec() / (2 * _FD_STEP)
        # continuous quaternion signs along the recording
        for i in range(1, n_frames):
            if quat[i] @ quat[i - 1] < 0:
                quat[i] = -quat[i]
        return Trajectory(pos, quat, vel, omega)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _horizontal(up: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return _unit(v - (v @ up) * up)


MAX_SPEED = 0.6  # m/s, peak speed of a profile (ramp: 1.875·amplitude/duration, bump: π·amplitude/duration)
MAX_TURN_RATE = 6.0  # rad/s, peak angular speed likewise


def _capped(m: Motion) -> Motion:
    """Short recordings get proportionally smaller ramps/bumps, so peak speeds stay hand-like."""
    if m.kind == "shake":
        return m
    ramp, bump = m.duration / 1.875, m.duration / np.pi
    k_rot = bump if m.kind == "tilt_pour" else ramp
    return replace(m, amplitude=min(m.amplitude, MAX_SPEED * ramp), lift=min(m.lift, MAX_SPEED * bump),
                   angle=float(np.clip(m.angle, -MAX_TURN_RATE * k_rot, MAX_TURN_RATE * k_rot)))


def sample_motion(kind: str, duration: float, p0: np.ndarray, q0: np.ndarray, gravity: np.ndarray,
                  rng: np.random.Generator) -> Motion:
    """Draw the parameters of a motion of ``kind`` starting at pose (p0 (3,) m, q0 (4,) XYZW)."""
    return _capped(_draw_motion(kind, duration, p0, q0, gravity, rng))


def _draw_motion(kind: str, duration: float, p0: np.ndarray, q0: np.ndarray, gravity: np.ndarray,
                 rng: np.random.Generator) -> Motion:
    up = -_unit(np.asarray(gravity, float))
    rand_axis = _unit(rng.normal(size=3))
    if kind == "lift_place":
        return Motion(kind, duration, p0, q0, up, _horizontal(up, rng), rng.uniform(0.0, 0.08),
                      rng.uniform(0.06, 0.15), rand_axis, np.deg2rad(rng.uniform(0, 25)))
    if kind == "tilt_pour":
        return Motion(kind, duration, p0, q0, up, _horizontal(up, rng), rng.uniform(0.0, 0.03),
                      rng.uniform(0.02, 0.06), _horizontal(up, rng), np.deg2rad(rng.uniform(40, 100)))
    if kind == "rotate":
        return Motion(kind, duration, p0, q0, up, _unit(rng.normal(size=3)), rng.uniform(0.0, 0.02),
                      rng.uniform(0.0, 0.02), rand_axis, np.deg2rad(rng.uniform(60, 160)))
    if kind == "shake":
        return Motion(kind, duration, p0, q0, up, _unit(rng.normal(size=3)), rng.uniform(0.015, 0.035),
                      0.0, rand_axis, np.deg2rad(rng.uniform(5, 15)), rng.uniform(1.5, 3.0),
                      rng.uniform(0, 2 * np.pi))
    if kind == "slide":
        return Motion(kind, duration, p0, q0, up, _horizontal(up, rng), rng.uniform(0.10, 0.25),
                      rng.uniform(0.0, 0.015), up, np.deg2rad(rng.uniform(-45, 45)))
    raise ValueError(f"unknown motion kind {kind!r}")


def _fraction_in_view(traj: Trajectory, obj: RigidObject, camera: Camera) -> float:
    px = pose_to_keypoints_px(traj.positions, traj.quats, obj.keypoints, camera)
    m = IMAGE_MARGIN
    ok = ((px[..., 0] > m * camera.width) & (px[..., 0] < (1 - m) * camera.width)
          & (px[..., 1] > m * camera.height) & (px[..., 1] < (1 - m) * camera.height))
    return float(ok.mean())


def place_motion(obj: RigidObject, kind: str, n_frames: int, fps: int, camera: Camera, gravity: np.ndarray,
                 depth_range: tuple[float, float], rng: np.random.Generator,
                 tries: int = 20) -> tuple[Motion, Trajectory]:
    """A motion of ``kind`` whose keypoints stay in view: the start COM is drawn at a depth in
    ``depth_range`` (m) behind a pixel of the image's central region, the start orientation uniformly;
    the draw whose keypoints stay inside the image most (all, usually) is kept."""
    best = None
    for _ in range(tries):
        z = rng.uniform(*depth_range)
        u = rng.uniform(0.35, 0.65) * camera.width
        v = rng.uniform(0.35, 0.65) * camera.height
        p0 = np.array([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z])
        q0 = Rotation.random(random_state=rng).as_quat()
        motion = sample_motion(kind, (n_frames - 1) / fps, p0, q0, gravity, rng)
        traj = motion.trajectory(n_frames, fps)
        score = _fraction_in_view(traj, obj, camera)
        if best is None or score > best[0]:
            best = (score, motion, traj)
        if score == 1.0:
            break
    return best[1], best[2]
