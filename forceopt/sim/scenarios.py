"""Seeded random rollout inputs of hand-held magnitude, shared by the simulator tests and benchmarks.

Magnitudes are those of a hand moving a ~0.1–1 kg object: a pose within a metre of the camera,
|v| ~ 0.3 m/s, |ω| ~ 2 rad/s, per-finger random forces ~ 0.3 N redrawn every frame, contacts on
the surface (~5 cm levers). Even so a small object tumbles up to |ω| ~ 50–80 rad/s within the
30 frames. Much larger forces (1 N per finger on the 0.3 kg bunny) drive ω into btMultiBody's
±100 clamp and make the free body chaotic; then two correct integrators differing by 1e-16 per
step drift apart to ~1e-9 over 30 frames, which says nothing about either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.geometry.rotations import random_unitquat
from forceopt.sim.base import N_CONTACTS


@dataclass(frozen=True)
class Scenario:
    """One rollout's inputs.

    Attributes:
        state0: (13,) ``[p, q(xyzw), v, ω]`` world frame, SI.
        forces: (T, K, 3) world frame, N.
        contacts: (K, 3) object frame, m (on the object's surface).
    """

    state0: np.ndarray
    forces: np.ndarray
    contacts: np.ndarray


def random_state(rng: np.random.Generator, v_scale: float = 0.3, w_scale: float = 2.0) -> np.ndarray:
    """(13,) random state: p ~ N([0, 0, 0.6], 0.1² I) m, uniform q, v ~ N(0, v_scale²), ω ~ N(0, w_scale²)."""
    p = np.array([0.0, 0.0, 0.6]) + 0.1 * rng.standard_normal(3)
    q = random_unitquat(1, rng)[0]
    return np.concatenate([p, q, v_scale * rng.standard_normal(3), w_scale * rng.standard_normal(3)])


def random_scenario(obj, n_frames: int, rng: np.random.Generator, force_scale: float = 0.3,
                    n_contacts: int = N_CONTACTS) -> Scenario:
    """Random state, per-frame forces ~ N(0, force_scale²) N, contacts sampled on ``obj.mesh``."""
    contacts = np.asarray(obj.mesh.vertices)[rng.choice(len(obj.mesh.vertices), n_contacts)]
    forces = force_scale * rng.standard_normal((n_frames, n_contacts, 3))
    return Scenario(random_state(rng), forces, np.asarray(contacts, float))
