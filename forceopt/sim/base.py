"""The simulator interface every backend implements, and its configuration.

A *rollout* takes an object, an initial state (13,) ``[p, q(xyzw), v, ω]`` (world frame, p = COM),
per-frame forces (T, K, 3) in N (world frame) applied at contact points (K, 3) in the object frame, and
returns the state at every video frame, (T+1, 13), the first row being the initial state.

Each video frame lasts ``sim_hz // fps`` substeps of ``1 / sim_hz`` s. By default a frame's forces are
held constant over all its substeps (zero-order hold, SI units). :class:`CompatConfig` reproduces the
authors' conventions instead (DESIGN.md §6) so numbers in the paper's units can be reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from forceopt.errors import ForceoptError

STATE_DIM = 13
N_CONTACTS = 5

# The authors' DatasetForce camera: unit gravity direction in the camera (= world) frame.
DATASETFORCE_GRAVITY_DIR = np.array([-0.1397, 0.8652, -0.4816])
G = 9.81  # m/s²


def default_gravity() -> tuple[float, float, float]:
    """Gravity of the DatasetForce camera, m/s², world (camera) frame."""
    d = DATASETFORCE_GRAVITY_DIR / np.linalg.norm(DATASETFORCE_GRAVITY_DIR)
    return tuple(float(x) for x in G * d)


@dataclass(frozen=True)
class CompatConfig:
    """The authors' simulation conventions (touchTorch), off by default.

    Attributes:
        impulse: apply each frame's force on its first substep only (instead of zero-order hold).
        mass_override: kg, replaces the object's mass (inertia scaled with it); None keeps the mass.
        gravity_magnitude: m/s², rescales the gravity vector (the authors used 1); None keeps it.
        force_multiplier: forces are multiplied by this before being applied (the authors used 4).
        damping: Bullet's default linear and angular damping coefficient c; the damping force is
            -c·m·(1 + |v|)·v and torque -c·I·(1 + |ω|)·ω (body frame), as btMultiBody applies it.
    """

    impulse: bool = True
    mass_override: float | None = 0.02
    gravity_magnitude: float | None = 1.0
    force_multiplier: float = 4.0
    damping: float = 0.04


@dataclass(frozen=True)
class SimConfig:
    """Time discretisation, gravity and conventions of a rollout.

    Attributes:
        fps: video frames per second.
        sim_hz: simulation steps per second; must be a multiple of ``fps``.
        gravity: (3,) m/s², world frame.
        compat: the authors' conventions, or None for SI + zero-order hold.
    """

    fps: int = 30
    sim_hz: int = 240
    gravity: tuple[float, float, float] = field(default_factory=default_gravity)
    compat: CompatConfig | None = None

    def __post_init__(self):
        if not (isinstance(self.fps, (int, np.integer)) and self.fps > 0):
            raise ForceoptError(f"fps: must be a positive integer, got {self.fps!r}")
        if not (isinstance(self.sim_hz, (int, np.integer)) and self.sim_hz > 0):
            raise ForceoptError(f"sim_hz: must be a positive integer, got {self.sim_hz!r}")
        if self.sim_hz % self.fps:
            raise ForceoptError(f"fps: {self.fps} does not divide the simulation rate {self.sim_hz} Hz")
        g = np.asarray(self.gravity, float)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ForceoptError(f"gravity: expected 3 finite numbers, got {self.gravity!r}")

    @property
    def substeps(self) -> int:
        """Simulation substeps per video frame."""
        return self.sim_hz // self.fps

    @property
    def dt(self) -> float:
        """Substep length, s."""
        return 1.0 / self.sim_hz

    def effective_gravity(self) -> np.ndarray:
        """(3,) gravity actually simulated (compat mode may rescale it), m/s²."""
        g = np.asarray(self.gravity, float)
        if self.compat is not None and self.compat.gravity_magnitude is not None:
            n = np.linalg.norm(g)
            g = g / n * self.compat.gravity_magnitude if n > 0 else g
        return g


class Simulator(Protocol):
    """What every backend provides (numpy in, numpy out, float64)."""

    name: str

    def rollout(self, obj, state0: np.ndarray, forces: np.ndarray, contacts: np.ndarray,
                config: SimConfig) -> np.ndarray:
        """states (T+1, 13) from state0 (13,), forces (T, K, 3) N world, contacts (K, 3) object frame."""
        ...
