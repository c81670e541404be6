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
from typing import Protocol, runtime_checkable

import numpy as np

# Re-exported: the constants live in forceopt.conventions so no layer needs the simulator for them.
from forceopt.conventions import (  # noqa: F401
    DATASETFORCE_GRAVITY_DIR,
    FORCE_FRAMES,
    N_CONTACTS,
    STATE_DIM,
    G,
    default_gravity,
)
from forceopt.errors import ForceoptError, check_choice

# btMultiBody clamps every world component of v and ω to this after each substep (measured, DESIGN §4).
VELOCITY_CLAMP = 100.0
# Bullet also limits the rotation integrated per substep (|ω|·dt > π/4 sets the half-angle formula's
# |ω| to π/(4·dt)); every replica reproduces it (forceopt.sim.integrator.ANGULAR_LIMIT), so it acts
# alike everywhere. The conformance suite checks every backend against PyBullet at 60, 120 and 240 Hz,
# the limit acting at 60 and 120; slower rates are refused as untested (at 30 fps, 60 Hz is 2 substeps).
MIN_SIM_HZ = 60
# How the authors' env built its body, which decides Bullet's inertia (forceopt.sim.compat).
COLLISION_SHAPES = ("urdf", "hull")


@dataclass(frozen=True)
class CompatConfig:
    """The authors' simulation environment (touchTorch's PhysicsEnv), off by default; every default
    reproduces what their env does (:mod:`forceopt.sim.compat` implements the conventions).

    Attributes:
        impulse: apply each frame's force on its first substep only (instead of zero-order hold).
        mass_override: kg, replaces the object's mass (their ``changeDynamics(mass=0.02)``); with
            ``bullet_inertia`` Bullet recomputes the inertia for it, else the object's inertia is
            scaled with the mass. None keeps the mass.
        gravity: the gravity vector their env sets, m/s² (their constant: the DatasetForce camera's
            direction, |g| = 1.0000128, not renormalised); None keeps ``SimConfig.gravity``.
        gravity_magnitude: m/s², rescales the gravity vector; None (theirs) keeps its magnitude.
        force_multiplier: forces are multiplied by this before being applied (the authors used 4).
        damping: Bullet's default linear and angular damping coefficient c (0.04; their env never
            sets it); the damping law is -c·m·(1 + |v|)·v and -c·I·(1 + |ω|)·ω, as btMultiBody applies it.
        float32: their numbers in float32, as their env holds them: the gravity vector (a float32
            tensor), the damping (Bullet's literal 0.04f), the forces, and the world contact points
            ``R_f32(q)·c + p`` computed in float32 from the frame-start pose (needs ``impulse``).
        snap_to_vertices: every contact is moved to the nearest vertex of the convex collision mesh
            (:func:`forceopt.sim.compat.collision_vertices`), as their env does; a finger whose
            nearest vertex is further than ``max_snap_distance`` gets no force.
        max_snap_distance: m, their MAXIMUM_CP_FINGER_DISTANCE (1; masked fingers sit at -100).
        bullet_inertia: the inertia Bullet computes for the convex collision shape — the box of its
            bounding box grown by collision margins, as Bullet adds them — instead of the mesh's exact
            inertia (:func:`forceopt.sim.compat.bullet_convex_inertia`).
        collision_shape: how their env's body was built, which decides those margins: "urdf" (theirs:
            ``loadURDF`` of the object's URDF, inertial origin at the COM; 8 margins when the COM is
            off the mesh origin, else 6) or "hull" (``createMultiBody`` on the hull's vertices; 6).
        collision_margin: m, Bullet's convex collision margin (0.001).
    """

    impulse: bool = True
    mass_override: float | None = 0.02
    gravity: tuple[float, float, float] | None = tuple(float(x) for x in DATASETFORCE_GRAVITY_DIR)
    gravity_magnitude: float | None = None
    force_multiplier: float = 4.0
    damping: float = 0.04
    float32: bool = True
    snap_to_vertices: bool = True
    max_snap_distance: float = 1.0
    bullet_inertia: bool = True
    collision_shape: str = "urdf"
    collision_margin: float = 0.001

    def __post_init__(self):
        if self.gravity is not None:
            g = np.asarray(self.gravity, float)
            if g.shape != (3,) or not np.isfinite(g).all():
                raise ForceoptError(f"compat.gravity: expected 3 finite numbers or None, got {self.gravity!r}")
            object.__setattr__(self, "gravity", tuple(float(x) for x in g))
        if self.float32 and not self.impulse:
            raise ForceoptError("compat.float32: the authors' float32 contact points are taken at the frame "
                                "start for a first-substep impulse; set impulse=True or float32=False")
        if not (np.isfinite(self.max_snap_distance) and self.max_snap_distance > 0):
            raise ForceoptError(f"compat.max_snap_distance: must be a positive finite number, "
                                f"got {self.max_snap_distance}")
        check_choice("compat.collision_shape", self.collision_shape, COLLISION_SHAPES)
        if not (np.isfinite(self.collision_margin) and self.collision_margin >= 0):
            raise ForceoptError(f"compat.collision_margin: must be a finite number >= 0, got {self.collision_margin}")


@dataclass(frozen=True)
class SimConfig:
    """Time discretisation, gravity and conventions of a rollout.

    Attributes:
        fps: video frames per second.
        sim_hz: simulation steps per second; a multiple of ``fps``, at least :data:`MIN_SIM_HZ`.
        gravity: (3,) m/s², world frame.
        compat: the authors' conventions, or None for SI + zero-order hold.
        force_frame: "world" — a frame's forces are fixed world vectors over its substeps (the
            paper's and PyBullet's WORLD_FRAME); "body" — fixed in the object frame, turning with it
            (PyBullet's LINK_FRAME); the input forces are world vectors at the frame's start either way.
            The default stays "world" here, the simulator's own convention: it is the authors' (their
            PhysicsEnv, which ``compat`` reproduces, applies world-frame forces) and what a dataset that
            records no frame was made with. The synthetic generator chooses "body"
            (:class:`forceopt.data.synth.config.SynthConfig`), and a fit or ``learn`` takes the frame
            from its dataset, never from this default.
    """

    fps: int = 30
    sim_hz: int = 240
    gravity: tuple[float, float, float] = field(default_factory=default_gravity)
    compat: CompatConfig | None = None
    force_frame: str = "world"

    def __post_init__(self):
        if not (isinstance(self.fps, (int, np.integer)) and self.fps > 0):
            raise ForceoptError(f"fps: must be a positive integer, got {self.fps!r}")
        if not (isinstance(self.sim_hz, (int, np.integer)) and self.sim_hz > 0):
            raise ForceoptError(f"sim_hz: must be a positive integer, got {self.sim_hz!r}")
        if self.sim_hz < MIN_SIM_HZ:
            raise ForceoptError(f"sim_hz: {self.sim_hz} Hz is below {MIN_SIM_HZ} Hz, the slowest rate at which "
                                "every backend is tested against PyBullet")
        if self.sim_hz % self.fps:
            raise ForceoptError(f"fps: {self.fps} does not divide the simulation rate {self.sim_hz} Hz")
        g = np.asarray(self.gravity, float)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ForceoptError(f"gravity: expected 3 finite numbers, got {self.gravity!r}")
        check_choice("force_frame", self.force_frame, FORCE_FRAMES)

    @property
    def substeps(self) -> int:
        """Simulation substeps per video frame."""
        return self.sim_hz // self.fps

    @property
    def dt(self) -> float:
        """Substep length, s."""
        return 1.0 / self.sim_hz

    def effective_gravity(self) -> np.ndarray:
        """(3,) gravity actually simulated, m/s²: compat may replace it, rescale it, round it to float32."""
        g = np.asarray(self.gravity, float)
        compat = self.compat
        if compat is not None:
            if compat.gravity is not None:
                g = np.asarray(compat.gravity, float)
            if compat.gravity_magnitude is not None:
                n = np.linalg.norm(g)
                g = g / n * compat.gravity_magnitude if n > 0 else g
            if compat.float32:
                g = g.astype(np.float32).astype(float)
        return g


@dataclass(frozen=True, eq=False)
class RolloutInfo:
    """Per-sample diagnostics of a rollout, (B,) arrays: numpy for the numpy backends, torch tensors
    (without grad, on the states' device, so reading them is the caller's choice of a host sync) for
    the torch backend.

    Attributes:
        clamp_hits: (B,) int, substeps at which btMultiBody's ±100 clamp of a v or ω component acted.
        nonfinite: (B,) bool, the sample's states became NaN/inf somewhere.
    """

    clamp_hits: np.ndarray
    nonfinite: np.ndarray


@dataclass(frozen=True, eq=False)
class Rollout:
    """What every backend's ``rollout`` returns.

    Attributes:
        states: (B, T+1, 13) state at every video frame, row 0 the initial state (q renormalised);
            torch for the torch backend (differentiable), float64 numpy for the others.
        substates: (B, T, n, 13) state at the start of every substep of every frame (n = substeps),
            or None unless requested (``substeps=True``).
        info: clamp hits and non-finite flags per sample.
    """

    states: object
    substates: object
    info: RolloutInfo


@runtime_checkable
class FrameModel(Protocol):
    """One object's frame dynamics under one :class:`SimConfig`: what the fit rolls out and
    linearises (:func:`forceopt.fit.trajectory.simulate`). A backend's :meth:`Simulator.frame_model`
    returns one: the exact CasADi model, central differences on PyBullet, torch autograd.

    States (13,) ``[p, q(xyzw), v, ω]`` world frame SI; forces (K, 3) N world; contacts (K, 3) m object frame.
    """

    name: str

    def step(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """The next video frame's state (13,)."""
        ...

    def linearise(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray):
        """A :class:`forceopt.sim.finite_diff.FrameJacobian` of one frame: next_state (13,), d_state
        (13, 13), d_force and d_contact (13, 3K)."""
        ...


@runtime_checkable
class Simulator(Protocol):
    """What every backend provides (:func:`forceopt.sim.make_simulator` returns one).

    ``bodies`` is a :class:`forceopt.sim.bodies.BodyBatch` of B (or N) samples; states are
    ``[p, q(xyzw), v, ω]`` world frame SI, forces N world frame, contacts m object frame (origin COM).
    The batch methods are each backend's own; the ``*_object`` conveniences (one object, float64
    numpy, validated; :class:`forceopt.sim.bodies.ObjectCalls`) are built on them.
    """

    name: str

    def rollout(self, bodies, state0, forces, contacts, substeps: bool = False) -> Rollout:
        """state0 (B, 13), forces (B, T, K, 3), contacts (B, K, 3) or (K, 3) -> :class:`Rollout`."""
        ...

    def step_frames(self, bodies, states, forces, contacts):
        """N independent one-frame steps: states (N, 13), forces (N, K, 3), contacts (N, K, 3) or
        (K, 3) -> next states (N, 13)."""
        ...

    def frame_jacobians(self, bodies, states, forces, contacts):
        """Derivatives of N independent frames: a :class:`forceopt.sim.finite_diff.FrameJacobian`
        with next_state (N, 13), d_state (N, 13, 13), d_force and d_contact (N, 13, 3K)."""
        ...

    def frame_model(self, obj, config: SimConfig) -> FrameModel:
        """The fit's model of ``obj``'s frames under ``config``, with this backend's Jacobians."""
        ...

    def rollout_object(self, obj, state0, forces, contacts, config: SimConfig) -> np.ndarray:
        """state0 (13,), forces (T, K, 3), contacts (K, 3) -> states (T+1, 13)."""
        ...

    def step_frame_object(self, obj, state, forces, contacts, config: SimConfig) -> np.ndarray:
        """state (13,), forces (K, 3), contacts (K, 3) -> the next state (13,)."""
        ...

    def step_frames_object(self, obj, states, forces, contacts, config: SimConfig) -> np.ndarray:
        """states (N, 13), forces (N, K, 3), contacts (N, K, 3) or (K, 3) -> next states (N, 13)."""
        ...

    def substep_states_object(self, obj, states, forces, contacts, config: SimConfig) -> np.ndarray:
        """states (T, 13), forces (T−1, K, 3), contacts (K, 3) -> (T−1, n, 13) the state at the start
        of every substep, each frame started from ``states[t]``."""
        ...
