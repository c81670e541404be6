"""Minimum-norm prior on the finger forces: residuals √w · F_tk (N), cost ½·w·Σ‖F_tk‖² (px²).

Motion fixes only the net wrench; among the force splits that reproduce it this term prefers the
smallest total squared force (DESIGN.md §7), the same criterion as the initialisation's SOCP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.fit.costs.base import Residual
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams, force_slice


@dataclass(frozen=True)
class MagnitudePrior:
    """weight: px²/N²."""

    weight: float
    name: str = "magnitude"
    needs_trajectory: bool = False

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        s = np.sqrt(self.weight)
        values = s * params.forces.ravel()
        J = None
        if jacobian:
            T1 = params.n_transitions
            J = np.zeros((values.size, PhysicalParams.size(T1)))
            J[:, force_slice(T1)] = s * np.eye(values.size)
        return Residual(self.name, values, J)
