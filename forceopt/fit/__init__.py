"""Per-sequence trajectory optimisation of fingertip forces through the simulator -> pseudo-labels.

Theseus-style separation: decision variables (:mod:`~forceopt.fit.variables`, :mod:`~forceopt.fit.cone`),
cost terms returning residuals (:mod:`~forceopt.fit.costs`), the objective
(:mod:`~forceopt.fit.objective`), solver adapters returning a result (:mod:`~forceopt.fit.solvers`),
frame models from :func:`forceopt.sim.make_simulator` (``frame_model``: the CasADi backend's exact
model or PyBullet with central differences; the fit holds no integrator), and the
pipeline (:func:`fit_sequence`) with its file writer (:func:`write_fit_outputs`).
"""

from forceopt.fit.config import FitConfig, Prior
from forceopt.fit.outputs import write_fit_outputs
from forceopt.fit.pipeline import fit_sequence
from forceopt.fit.result import FitResult, FitSummary

__all__ = ["FitConfig", "FitResult", "FitSummary", "Prior", "fit_sequence", "write_fit_outputs"]
