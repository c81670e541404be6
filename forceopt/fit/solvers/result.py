"""What every solver adapter returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Status vocabulary shared by the adapters (and written to result files).
CONVERGED = "converged"
MAX_ITER = "max_iter"
FAILED = "failed"


@dataclass(frozen=True)
class SolverResult:
    """Outcome of one solve.

    Attributes:
        solver: "scipy" or "casadi".
        x: (n_x,) final decision vector.
        status: "converged", "max_iter" or "failed".
        message: the backend's own words (least_squares message, IPOPT return status).
        iterations: solver iterations (least_squares: Jacobian evaluations; IPOPT: iter_count).
        n_evaluations: objective evaluations (rollouts).
        cost: final 0.5·‖r‖², px².
        history: cost after each objective evaluation, px².
        seconds: wall time of the solve, s.
    """

    solver: str
    x: np.ndarray
    status: str
    message: str
    iterations: int
    n_evaluations: int
    cost: float
    history: tuple[float, ...]
    seconds: float

    @property
    def success(self) -> bool:
        return self.status == CONVERGED
