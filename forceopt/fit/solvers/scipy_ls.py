"""SciPy ``least_squares`` (trust-region reflective) on an :class:`~forceopt.fit.objective.Objective`.

Bounds come from the layout: with the pyramid parameterisation the force weights are ≥ 0, which keeps
every finger inside its (inscribed) friction cone (see :mod:`forceopt.fit.cone`). The robust loss is
already inside the residuals, so ``loss="linear"`` here. ``x_scale="jac"`` equilibrates the very
different column scales (N of force vs m/s of velocity); ``tr_solver="exact"`` (dense SVD, n_x of a
few hundred) copes with the priors' small curvature in the grasp map's null space.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares

from forceopt.fit.objective import Objective
from forceopt.fit.solvers.result import CONVERGED, FAILED, MAX_ITER, SolverResult


def solve_scipy(objective: Objective, x0: np.ndarray, max_iter: int = 100, tol: float = 1e-10) -> SolverResult:
    """Minimise 0.5·‖r(x)‖² from ``x0`` (n_x,) within the layout's bounds.

    ``max_iter`` bounds the objective evaluations at 4× that (TRF evaluates about once per
    iteration, more on rejected steps); ``tol`` is used for ftol, xtol and gtol.
    """
    history: list[float] = []

    def fun(x):
        r = objective.residuals(x)
        history.append(0.5 * float(r @ r))
        return r

    lb, ub = objective.bounds()
    x0 = np.clip(np.asarray(x0, float), lb, ub)
    t0 = time.perf_counter()
    try:
        sol = least_squares(fun, x0, jac=objective.jacobian, bounds=(lb, ub), method="trf",
                            x_scale="jac", tr_solver="exact", ftol=tol, xtol=tol, gtol=tol,
                            max_nfev=4 * max_iter)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as e:
        return SolverResult("scipy", x0, FAILED, f"{type(e).__name__}: {e}", 0, len(history),
                            float("nan"), tuple(history), time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if sol.status > 0 and np.isfinite(sol.cost):
        status = CONVERGED
    elif sol.status == 0:
        status = MAX_ITER
    else:
        status = FAILED
    return SolverResult("scipy", sol.x, status, str(sol.message), int(sol.njev or 0), int(sol.nfev),
                        float(sol.cost), tuple(history), seconds)
