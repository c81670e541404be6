"""Temporal-smoothness prior: residuals √w · (F_{t+1,k} − F_{t,k}) (N), cost in px².

Fingers change their force gradually between video frames; this term penalises frame-to-frame jumps.
It leaves a *constant* internal squeeze undetermined, so it is always paired with (a little of) the
magnitude prior (see :class:`forceopt.fit.config.Prior`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.fit.costs.base import Residual
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams, force_slice


@dataclass(frozen=True)
class SmoothnessPrior:
    """weight: px²/N²."""

    weight: float
    name: str = "smoothness"
    needs_trajectory: bool = False

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        s = np.sqrt(self.weight)
        F = params.forces.reshape(params.n_transitions, -1)  # (T−1, 3K)
        values = s * (F[1:] - F[:-1]).ravel()
        J = None
        if jacobian:
            T1, n = F.shape
            # D: (T−2, T−1) first-difference matrix, Kronecker with the per-frame identity.
            D = np.eye(T1, k=1)[:-1] - np.eye(T1)[:-1]
            J = np.zeros((values.size, PhysicalParams.size(T1)))
            J[:, force_slice(T1)] = s * np.kron(D, np.eye(n))
        return Residual(self.name, values, J)
