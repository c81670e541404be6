"""Solver adapters: each takes an Objective and a start and returns a SolverResult."""

from forceopt.fit.solvers.casadi_ipopt import solve_casadi
from forceopt.fit.solvers.result import SolverResult
from forceopt.fit.solvers.scipy_ls import solve_scipy

__all__ = ["SolverResult", "solve_casadi", "solve_scipy"]
