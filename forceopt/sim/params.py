"""The numbers a backend actually integrates with, resolved once from an object and a SimConfig.

Both backends (PyBullet and the torch replica) read the same :class:`Dynamics`, so the SI default and
the authors' compatibility conventions (DESIGN.md §6) are decided in exactly one place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.errors import ForceoptError, check_positive
from forceopt.sim.base import VELOCITY_CLAMP, SimConfig

__all__ = ["VELOCITY_CLAMP", "Dynamics", "resolve_dynamics"]


@dataclass(frozen=True, eq=False)
class Dynamics:
    """Resolved physical parameters of one rollout.

    Attributes:
        mass: kg (the compat mass override applied).
        inertia: (3, 3) body-frame inertia about the COM, kg·m² (scaled with the mass override).
        gravity: (3,) m/s², world frame (compat may rescale its magnitude).
        dt: substep length, s.
        substeps: substeps per video frame.
        force_substeps: how many of a frame's first substeps carry its force (all: zero-order hold;
            1: the authors' impulse convention).
        force_scale: factor applied to every force before it acts (compat force multiplier, else 1).
        damping: btMultiBody damping coefficient c (0 in SI mode): the body is slowed by
            c·(1 + |v|)·v and c·(1 + |ω|)·ω per unit time.
    """

    mass: float
    inertia: np.ndarray
    gravity: np.ndarray
    dt: float
    substeps: int
    force_substeps: int
    force_scale: float
    damping: float


def resolve_dynamics(obj, config: SimConfig) -> Dynamics:
    """Dynamics of ``obj`` under ``config`` (SI + zero-order hold unless ``config.compat`` is set)."""
    if not isinstance(config, SimConfig):
        raise ForceoptError(f"config: expected a SimConfig, got {type(config).__name__}")
    mass = float(obj.mass)
    inertia = np.asarray(obj.inertia, float)
    check_positive("object mass", mass)
    compat = config.compat
    force_substeps, scale, damping = config.substeps, 1.0, 0.0
    if compat is not None:
        if compat.mass_override is not None:
            check_positive("compat.mass_override", float(compat.mass_override))
            inertia = inertia * (float(compat.mass_override) / mass)
            mass = float(compat.mass_override)
        if compat.bullet_inertia:
            from forceopt.sim.compat import object_bullet_inertia

            inertia = object_bullet_inertia(obj, mass, compat.collision_margin, compat.collision_shape)
        if compat.gravity_magnitude is not None and not (
            np.isfinite(compat.gravity_magnitude) and compat.gravity_magnitude >= 0
        ):
            raise ForceoptError(
                f"compat.gravity_magnitude: must be a finite number >= 0, got {compat.gravity_magnitude}"
            )
        if not np.isfinite(compat.force_multiplier):
            raise ForceoptError(f"compat.force_multiplier: must be finite, got {compat.force_multiplier}")
        if not (np.isfinite(compat.damping) and compat.damping >= 0):
            raise ForceoptError(f"compat.damping: must be a finite number >= 0, got {compat.damping}")
        force_substeps = 1 if compat.impulse else config.substeps
        scale, damping = float(compat.force_multiplier), float(compat.damping)
        if compat.float32:  # Bullet's default is the float literal 0.04f
            damping = float(np.float32(damping))
    return Dynamics(mass, inertia, config.effective_gravity(), config.dt, config.substeps,
                    force_substeps, scale, damping)
