"""The objective: a frame model, the decision-variable layout and the cost terms, as one
least-squares function r(x) with its Jacobian J(x) = [dr_term/dθ]_terms · dθ/dx.

Solver adapters (:mod:`forceopt.fit.solvers`) see only this object (theseus-style): ``residuals``,
``jacobian``, ``cost``, the bounds, and the physical parameters of any x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.fit.costs.base import CostTerm, Residual
from forceopt.fit.trajectory import FrameModel, Trajectory, simulate
from forceopt.fit.variables import PhysicalParams, VariableLayout


@dataclass(frozen=True)
class ObjectiveValue:
    """r(x) and, when asked, J(x).

    Attributes:
        residuals: (m,) all terms stacked in ``terms`` order.
        jacobian: (m, n_x) or None.
        terms: one :class:`Residual` per cost term (Jacobians w.r.t. θ).
        trajectory: the simulated states (T, 13).
        params: θ(x).
    """

    residuals: np.ndarray
    jacobian: np.ndarray | None
    terms: tuple[Residual, ...]
    trajectory: Trajectory
    params: PhysicalParams

    @property
    def cost(self) -> float:
        """0.5·‖r‖², px²."""
        return 0.5 * float(self.residuals @ self.residuals)

    def term_costs(self) -> dict[str, float]:
        return {t.name: t.cost for t in self.terms}


class Objective:
    """r(x) over the decision vector of ``layout`` (one evaluation cached: solvers ask for r and J
    at the same x)."""

    def __init__(self, model: FrameModel, state0: np.ndarray, layout: VariableLayout,
                 terms: list[CostTerm], eager_jacobian: bool = True):
        self.model = model
        self.state0 = np.asarray(state0, float)
        self.layout = layout
        self.terms = tuple(terms)
        # With a cheap model, compute J alongside r (least_squares asks for J at the same x next);
        # with FD-PyBullet, only on request (rejected trial steps would waste 87 rollouts per frame).
        self.eager_jacobian = eager_jacobian
        self._cache: tuple[bytes, bool, ObjectiveValue] | None = None
        self.n_evaluations = 0
        self.n_jacobians = 0

    @property
    def size(self) -> int:
        return self.layout.size

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.layout.bounds()

    def evaluate(self, x: np.ndarray, jacobian: bool = True) -> ObjectiveValue:
        x = np.asarray(x, float)
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key and (self._cache[1] or not jacobian):
            return self._cache[2]
        params = self.layout.params(x)
        traj = simulate(self.model, self.state0, params, jacobian=jacobian)
        res = tuple(t.evaluate(traj, params, jacobian) for t in self.terms)
        r = np.concatenate([t.values for t in res])
        J = np.concatenate([t.jacobian for t in res]) @ self.layout.d_params(x) if jacobian else None
        self.n_evaluations += 1
        self.n_jacobians += int(jacobian)
        value = ObjectiveValue(r, J, res, traj, params)
        self._cache = (key, jacobian, value)
        return value

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(x, jacobian=self.eager_jacobian).residuals

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(x, jacobian=True).jacobian

    def cost(self, x: np.ndarray) -> float:
        return self.evaluate(x, jacobian=False).cost
