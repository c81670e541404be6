"""Minimum-norm prior on the finger forces: residuals √w · (F_tk − F⁰_tk) (N), cost in px².

With the default reference F⁰ = 0: motion fixes only the net wrench; among the force splits that
reproduce it this term prefers the smallest total squared force (DESIGN.md §7), the same criterion as
the initialisation's SOCP. With a reference (the previous frame's forces) it is the one-frame form of
the smoothness prior, which the frame-by-frame warm start uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.fit.costs.base import Residual
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams, force_slice


@dataclass(frozen=True)
class MagnitudePrior:
    """weight: px²/N²; reference: (T−1, K, 3) world N, or None for zero."""

    weight: float
    reference: np.ndarray | None = None
    name: str = "magnitude"
    needs_trajectory: bool = False

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        s = np.sqrt(self.weight)
        ref = 0.0 if self.reference is None else self.reference
        values = s * (params.forces - ref).ravel()
        J = None
        if jacobian:
            T1 = params.n_transitions
            J = np.zeros((values.size, PhysicalParams.size(T1)))
            J[:, force_slice(T1)] = s * np.eye(values.size)
        return Residual(self.name, values, J)
