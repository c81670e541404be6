"""Conventions and constants every layer may import without importing the simulator.

State layout, contact count, the DatasetForce gravity and the force frames (DESIGN.md §3): a state
is 13 numbers ``[p(3) COM m, q(4) XYZW unit, v(3) m/s, ω(3) rad/s]`` in the world (= camera) frame;
a hand has ``N_CONTACTS`` fingertips (thumb, index, middle, ring, pinky).
"""

from __future__ import annotations

import numpy as np

STATE_DIM = 13
N_CONTACTS = 5

# Slices of the state vector.
STATE_POS = slice(0, 3)
STATE_QUAT = slice(3, 7)
STATE_VEL = slice(7, 10)
STATE_OMEGA = slice(10, 13)

# The authors' DatasetForce camera: gravity direction in the camera (= world) frame, as their release
# stores it (not exactly unit: |d| = 1.0000128).
DATASETFORCE_GRAVITY_DIR = np.array([-0.1397, 0.8652, -0.4816])
G = 9.81  # m/s²

# The frame a frame's forces are held in over its substeps (forceopt.sim.SimConfig.force_frame): fixed
# world vectors (PyBullet's WORLD_FRAME) or fixed in the object frame, turning with it (LINK_FRAME).
FORCE_FRAMES = ("world", "body")
# A dataset whose config records no frame was simulated with world-frame forces: the authors' release
# (their PhysicsEnv applies WORLD_FRAME forces) and forceopt datasets written before the frame was recorded.
UNRECORDED_FORCE_FRAME = "world"


def default_gravity() -> tuple[float, float, float]:
    """Gravity of the DatasetForce camera, m/s², world (camera) frame: G times the unit direction."""
    d = DATASETFORCE_GRAVITY_DIR / np.linalg.norm(DATASETFORCE_GRAVITY_DIR)
    return tuple(float(x) for x in G * d)


__all__ = ["DATASETFORCE_GRAVITY_DIR", "FORCE_FRAMES", "G", "N_CONTACTS", "STATE_DIM", "STATE_OMEGA",
           "STATE_POS", "STATE_QUAT", "STATE_VEL", "UNRECORDED_FORCE_FRAME", "default_gravity"]
