"""Keeps fitted contact points near their reference: residuals √w · (c_k − c0_k) (m), cost in px².

Only active with ``--fit-contacts``. With forces free, moving a contact changes little that the forces
cannot compensate, so contact points are weakly observable from motion; this anchor (default
1e3 px²/m², i.e. 1 cm costs 0.05 px²) keeps them from drifting where the data does not ask for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.fit.costs.base import Residual
from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams, contact_slice


@dataclass(frozen=True)
class ContactAnchor:
    """weight: px²/m²; reference: (K, 3) object frame, m."""

    weight: float
    reference: np.ndarray
    name: str = "contact_anchor"
    needs_trajectory: bool = False

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual:
        s = np.sqrt(self.weight)
        values = s * (params.contacts - self.reference).ravel()
        J = None
        if jacobian:
            J = np.zeros((values.size, PhysicalParams.size(params.n_transitions)))
            J[:, contact_slice(params.n_transitions)] = s * np.eye(values.size)
        return Residual(self.name, values, J)
