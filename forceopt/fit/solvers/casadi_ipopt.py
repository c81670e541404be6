"""CasADi/IPOPT on an :class:`~forceopt.fit.objective.Objective`, friction cones as constraints.

The cost ½‖r(x)‖² enters IPOPT through CasADi callbacks (any frame model works, the exact CasADi model or
FD-PyBullet): value ½‖r‖², gradient Jᵀr, and as its Hessian the Gauss-Newton matrix JᵀJ (positive
semi-definite; the residuals' curvature, which IPOPT's exact Hessian would need from second
derivatives of the simulator, is dropped — the same model least_squares uses). The cones are
symbolic, exact constraints on the force variables (world components):

    n·f ≥ 0,   μ²(n·f)² − ‖f − (n·f)n‖² ≥ 0      (per finger and frame; normals given, world frame)
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from forceopt.fit.cone import cone_constraints
from forceopt.fit.objective import Objective
from forceopt.fit.solvers.result import CONVERGED, FAILED, MAX_ITER, SolverResult

_CONVERGED = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
_MAX_ITER = {"Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded"}


class _Value:
    """r, J of the objective at the last x asked (shared by the three callbacks)."""

    def __init__(self, objective: Objective, history: list):
        self.objective = objective
        self.history = history

    def at(self, x):
        v = self.objective.evaluate(np.asarray(x, float).ravel(), jacobian=True)
        return v.residuals, v.jacobian

    def cost(self, x) -> float:
        r, _ = self.at(x)
        c = 0.5 * float(r @ r)
        self.history.append(c)
        return c


class _Hessian(ca.Callback):
    """(x, f, g) -> (JᵀJ, 0): the Jacobian of the gradient callback (Gauss-Newton)."""

    def __init__(self, value: _Value, n: int):
        ca.Callback.__init__(self)
        self.value, self.n = value, n
        self.construct("gn_hessian", {})

    def get_n_in(self):
        return 3

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        return [ca.Sparsity.dense(self.n, 1), ca.Sparsity.dense(1, 1), ca.Sparsity.dense(1, self.n)][i]

    def get_sparsity_out(self, i):
        return [ca.Sparsity.dense(self.n, self.n), ca.Sparsity.dense(self.n, 1)][i]

    def eval(self, args):
        _, J = self.value.at(args[0])
        return [ca.DM(J.T @ J), ca.DM.zeros(self.n, 1)]


class _Gradient(ca.Callback):
    """(x, f) -> Jᵀr as a (1, n) row: the Jacobian of the cost callback."""

    def __init__(self, value: _Value, n: int):
        ca.Callback.__init__(self)
        self.value, self.n = value, n
        self._keep = []  # CasADi may ask more than once; every returned callback must stay alive
        self.construct("gn_gradient", {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return [ca.Sparsity.dense(self.n, 1), ca.Sparsity.dense(1, 1)][i]

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.n)

    def eval(self, args):
        r, J = self.value.at(args[0])
        return [ca.DM((J.T @ r)[None, :])]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._keep.append(_Hessian(self.value, self.n))
        return self._keep[-1]


class _Cost(ca.Callback):
    """x -> ½‖r(x)‖²."""

    def __init__(self, value: _Value, n: int):
        ca.Callback.__init__(self)
        self.value, self.n = value, n
        self._keep = []
        self.construct("ls_cost", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, args):
        return [ca.DM(self.value.cost(args[0]))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._keep.append(_Gradient(self.value, self.n))
        return self._keep[-1]


def solve_casadi(objective: Objective, x0: np.ndarray, normals: np.ndarray, mu: float,
                 max_iter: int = 100, tol: float = 1e-10) -> SolverResult:
    """Minimise ½‖r(x)‖² with IPOPT, the forces (the first 3·N entries of x, world components, row
    major) constrained to their cones.

    Args:
        objective: over a layout with :class:`~forceopt.fit.cone.ComponentForces`.
        x0: (n_x,) start. normals: (N, 3) world unit normals, one per (frame, finger), row-major.
        mu: friction coefficient. max_iter: IPOPT iterations. tol: IPOPT's ``tol`` (scaled NLP error).
    """
    n = objective.size
    history: list[float] = []
    value = _Value(objective, history)
    cost = _Cost(value, n)
    x = ca.MX.sym("x", n)
    n_f = normals.shape[0] * 3
    g_normal, g_cone = cone_constraints(x[:n_f], np.asarray(normals, float), mu)
    g = ca.vertcat(g_normal, g_cone)
    lbx, ubx = objective.bounds()
    opts = {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol),
        "ipopt.acceptable_tol": max(float(tol) * 1e3, 1e-8),
        # The start is the warm start's (near-optimal) answer: begin with a small barrier.
        "ipopt.mu_init": 1e-6, "ipopt.warm_start_init_point": "yes",
        "ipopt.bound_push": 1e-9, "ipopt.bound_frac": 1e-9,
    }
    solver = ca.nlpsol("fit", "ipopt", {"x": x, "f": cost(x), "g": g}, opts)
    t0 = time.perf_counter()
    try:
        sol = solver(x0=np.asarray(x0, float), lbx=lbx, ubx=ubx, lbg=0.0, ubg=np.inf)
        stats = solver.stats()
    except RuntimeError as e:
        return SolverResult("casadi", np.asarray(x0, float), FAILED, f"IPOPT error: {e}".splitlines()[0], 0,
                            objective.n_evaluations, float("nan"), tuple(history), time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    ret = str(stats.get("return_status", "unknown"))
    status = CONVERGED if ret in _CONVERGED else MAX_ITER if ret in _MAX_ITER else FAILED
    xs = np.asarray(sol["x"], float).ravel()
    return SolverResult("casadi", xs, status, ret, int(stats.get("iter_count", 0)), objective.n_evaluations,
                        float(sol["f"]), tuple(history), seconds)
