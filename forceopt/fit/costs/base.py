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
from forceopt.fit.variables import PhysicalParams, force_slice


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


def per_frame_jacobian(d_quat: np.ndarray, d_forces: np.ndarray, traj: Trajectory) -> np.ndarray:
    """(T−1, m, n_θ) d g_t/dθ of per-frame residuals g_t(q_t, F_t) that read frame t's simulated
    start rotation q_t and its forces F_t: ``d_quat`` (T−1, m, 4) through the trajectory's Jacobian,
    plus ``d_forces`` (T−1, m, 3K) on frame t's block of θ's forces."""
    J = np.einsum("tmq,tqp->tmp", d_quat, traj.d_params[:-1, 3:7, :])
    T1, n = d_forces.shape[0], d_forces.shape[2]
    fs = force_slice(T1)
    for t in range(T1):
        J[t, :, fs.start + t * n:fs.start + (t + 1) * n] += d_forces[t]
    return J
