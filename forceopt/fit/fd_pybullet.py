"""The FD-PyBullet frame model — the paper's way: PyBullet rollouts, central-difference Jacobians.

Each linearisation costs 1 + 2·(13 + 15 + 15) = 87 one-frame PyBullet rollouts (one batched
``step_frames`` call) with the paper's steps h_s = h_f = 0.01, h_c = 0.05
(:func:`forceopt.sim.finite_diff.fd_frame_jacobian`); :mod:`forceopt.fit.trajectory` chains them
through time. Central differences are exact up to O(h²) times the third derivative: the frame map is
nearly linear in the forces, so the force columns are accurate to ~1e-9 relative, the state and
contact columns to ~1e-5 — enough for the solver to reach the same optimum as the exact replica
(the residuals, hence the optimum, come from the same physics to 1e-12).
"""

from __future__ import annotations

import numpy as np

from forceopt.objects.rigid import RigidObject
from forceopt.sim import make_simulator
from forceopt.sim.base import SimConfig
from forceopt.sim.finite_diff import FDSteps, FrameJacobian, fd_frame_jacobian


class FDPyBulletModel:
    """Frame dynamics by PyBullet with finite-difference Jacobians (picklable: PyBullet state is
    recreated lazily in each process by the backend)."""

    name = "pybullet"

    def __init__(self, obj: RigidObject, config: SimConfig, steps: FDSteps | None = None):
        self.obj = obj
        self.config = config
        self.steps = steps or FDSteps()
        self.sim = make_simulator("pybullet")

    def step(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """Next frame's state (13,) from state (13,), forces (K, 3) N world, contacts (K, 3) object."""
        return self.sim.step_frame_object(self.obj, state, forces, contacts, self.config)

    def linearise(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> FrameJacobian:
        return fd_frame_jacobian(self.sim, self.obj, state, forces, contacts, self.config, self.steps)
