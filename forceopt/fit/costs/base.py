"""What a cost term returns: named residuals and their Jacobian w.r.t. the physical parameters θ.

The objective is ``0.5 · Σ_terms ‖r‖²``; a term's residuals already carry the square root of its
weight (and, for the reprojection term, the robust loss), so solvers see one plain least-squares
problem. Jacobians are w.r.t. the flat :class:`forceopt.fit.variables.PhysicalParams` vector θ; the
objective chains them to the decision vector x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from forceopt.fit.trajectory import Trajectory
from forceopt.fit.variables import PhysicalParams


@dataclass(frozen=True)
class Residual:
    """Residuals of one cost term.

    Attributes:
        name: the term's name ("reprojection", "magnitude", ...).
        values: (m,) residuals (units: see the term; ``0.5·‖values‖²`` is its cost in px²).
        jacobian: (m, n_θ) d values / dθ, or None when not requested.
    """

    name: str
    values: np.ndarray
    jacobian: np.ndarray | None

    @property
    def cost(self) -> float:
        return 0.5 * float(self.values @ self.values)


class CostTerm(Protocol):
    """A term of the objective: depends on the simulated trajectory and/or directly on θ."""

    name: str
    needs_trajectory: bool

    def evaluate(self, traj: Trajectory | None, params: PhysicalParams, jacobian: bool) -> Residual: ...
