"""What one fit returns: the pseudo-label forces, the simulated trajectory, errors and solver record."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from forceopt.fit.config import FitConfig
from forceopt.fit.evidence import EvidenceChoice
from forceopt.fit.scales import NoiseEstimate
from forceopt.fit.uncertainty import WrenchUncertainty
from forceopt.fit.verdict import Verdict
from forceopt.metrics import GroundTruthMetrics


@dataclass(frozen=True)
class Timings:
    """Wall times of the stages of a fit, s."""

    init: float
    warm_start: float
    solve: float
    total: float


@dataclass(frozen=True)
class FitSummary:
    """The scalar record of a fit (the ``--json`` line; NaN where there is no ground truth).

    Attributes:
        sequence, status ("converged" | "max_iter" | "failed"), solver, sim, prior.
        kp_error_px: mean px error over visible keypoints of the simulated frames (1..T−1).
        kp_error_init_px: the same for the initialisation's forces simulated alone.
        seconds: total wall time of the fit, s. iterations: solver iterations (all solves summed).
        cone_violation_N: max distance of a force outside its friction cone, N.
        verdict: "ok" | "suspect" | "failed" (reasons in the result files); sigma_px: the estimated
            annotation noise σ̂, px per coordinate; residual_rms_px: the fit's residual RMS per coordinate.
        net_force_rel_error ... translation_error_m: see :mod:`forceopt.metrics`.
    """

    sequence: str
    status: str
    solver: str
    sim: str
    prior: str
    kp_error_px: float
    kp_error_init_px: float
    seconds: float
    iterations: int
    cone_violation_N: float
    verdict: str = ""
    sigma_px: float = float("nan")
    residual_rms_px: float = float("nan")
    net_force_rel_error: float = float("nan")
    net_torque_rel_error: float = float("nan")
    net_torque_rms_error_Nm: float = float("nan")
    contact_force_rel_error: float = float("nan")
    rotation_error: float = float("nan")
    translation_error_m: float = float("nan")


def net_force_shift(forces: np.ndarray, free_net: np.ndarray | None) -> float:
    """‖ΣF − free_net‖ / ‖free_net‖ over all frames (forces (T−1, K, 3), free_net (T−1, 3), N); NaN when
    there is no ``free_net`` or the forces are not finite."""
    if free_net is None or not np.isfinite(forces).all():
        return float("nan")
    return float(np.linalg.norm(forces.sum(1) - free_net) / max(float(np.linalg.norm(free_net)), 1e-12))


@dataclass(frozen=True)
class FitResult:
    """Everything a fit produced (T frames, K = 5 contacts).

    Attributes:
        sequence: the sequence id; timestamps: its T frame times (the pseudo-label key).
        status: "converged", "max_iter" or "failed"; message: the solver's words.
        config: the resolved :class:`FitConfig`; weights: (w_magnitude, w_smooth) px²/N² used.
        forces: (T−1, K, 3) fitted forces, world frame, N (the pseudo-label).
        contacts: (K, 3) contact points used, object frame, m.
        velocity0: (6,) initial [v (m/s), ω (rad/s)] used.
        states: (T, 13) simulated trajectory under ``forces``.
        keypoints_px: (T, 10, 2) simulated keypoints, px.
        observed_px: (T, 10, 2) the annotations fitted (NaN where invisible), px.
        kp_errors_px: (T, 10) per-keypoint px error, NaN where not annotated.
        init_forces: (T−1, K, 3) the initialisation's forces; init_states: (T, 13) their rollout.
        kp_error_px, kp_error_init_px: see :class:`FitSummary`.
        iterations, n_evaluations: solver iterations and objective evaluations, all solves summed.
        history: cost (px²) after each objective evaluation of the final solve.
        term_costs: ((name, cost px²), ...) of the final objective.
        cone_violation_N: see :mod:`forceopt.metrics`.
        timings: per stage.
        ground_truth: errors against the truth, or None.
        force_reference: (T−1, K, 3) world N, the split the minimum-norm prior pulled towards, or None
            for zero (the default; see ``fit_sequence``).
        noise: the sequence's annotation-noise estimate σ̂ (:mod:`forceopt.fit.scales`).
        weight_N: m|g| of the object, N (the force scale).
        residual_rms_px: RMS per coordinate of the fit's keypoint residuals (frames 1..T−1), px.
        robust_scale_px: the robust loss's scale used, px.
        verdict: ok / suspect / failed with reasons (:mod:`forceopt.fit.verdict`).
        uncertainty: per-frame covariances of the net force and torque (:mod:`forceopt.fit.uncertainty`),
            None for a failed fit.
        evidence: the refinement's marginal-likelihood choice of the smoothness weight
            (:mod:`forceopt.fit.evidence`), or None (fixed weight, no smoothness prior, no refinement).
        free_net_force: (T−1, 3) N, the net force of the refinement's penalty-free rounds, before the cone
            stage moved the split (None without the refinement); see :attr:`cone_shift`.
        force_frame: the simulator's force frame the fit ran in (``SimConfig.force_frame``); see
            :attr:`net_torque_observable`.
    """

    sequence: str
    timestamps: tuple[str, ...]
    status: str
    message: str
    config: FitConfig
    weights: tuple[float, float]
    forces: np.ndarray
    contacts: np.ndarray
    velocity0: np.ndarray
    states: np.ndarray
    keypoints_px: np.ndarray
    observed_px: np.ndarray
    kp_errors_px: np.ndarray
    init_forces: np.ndarray
    init_states: np.ndarray
    kp_error_px: float
    kp_error_init_px: float
    iterations: int
    n_evaluations: int
    history: tuple[float, ...]
    term_costs: tuple[tuple[str, float], ...]
    cone_violation_N: float
    timings: Timings
    ground_truth: GroundTruthMetrics | None = None
    force_reference: np.ndarray | None = None
    noise: NoiseEstimate | None = None
    weight_N: float = float("nan")
    residual_rms_px: float = float("nan")
    robust_scale_px: float = float("nan")
    verdict: Verdict | None = None
    uncertainty: WrenchUncertainty | None = None
    evidence: EvidenceChoice | None = None
    free_net_force: np.ndarray | None = None
    force_frame: str = "world"

    @property
    def net_torque_observable(self) -> bool:
        """Whether the keypoints determine the net torque: with forces held in the body frame the squeeze
        forces are an exact null space of the motion; held in the world frame, the lever arms turn under
        them during a frame, so the torque also depends on the squeeze split, which only the prior sets
        (DESIGN.md §7, :func:`forceopt.metrics.net_torque`). The net force is observable in both."""
        return self.force_frame == "body"

    @property
    def cone_shift(self) -> float:
        """‖ΣF − ΣF_free‖ / ‖ΣF_free‖ over all frames: how far the cone stage moved the net force from the
        penalty-free fit's (0 when the split was inside the cones already); NaN without it."""
        return net_force_shift(self.forces, self.free_net_force)

    @property
    def metrics(self) -> FitSummary:
        gt = dataclasses.asdict(self.ground_truth) if self.ground_truth is not None else {}
        return FitSummary(self.sequence, self.status, self.config.solver, self.config.sim, self.config.prior,
                          self.kp_error_px, self.kp_error_init_px, self.timings.total, self.iterations,
                          self.cone_violation_N, "" if self.verdict is None else self.verdict.label,
                          float("nan") if self.noise is None else self.noise.sigma_px, self.residual_rms_px, **gt)

    def summary_dict(self) -> dict:
        """The ``--json`` object: the summary's fields (NaN → None, so the JSON is strict)."""
        out = {}
        for k, v in dataclasses.asdict(self.metrics).items():
            out[k] = None if isinstance(v, float) and not np.isfinite(v) else v
        if self.ground_truth is None:
            for k in ("net_force_rel_error", "net_torque_rel_error", "net_torque_rms_error_Nm", "contact_force_rel_error",
                      "rotation_error", "translation_error_m"):
                out.pop(k)
        out["message"] = self.message
        out["verdict_reasons"] = [] if self.verdict is None else list(self.verdict.reasons)
        out["verdict_notes"] = [] if self.verdict is None else list(self.verdict.notes)
        if self.verdict is not None and self.verdict.diagnostics is not None:
            out["verdict_diagnostics"] = self.verdict.diagnostics.to_dict()
        if self.evidence is not None:
            out["lambda_smooth"] = self.evidence.lambda_smooth  # the marginal likelihood's choice
        if np.isfinite(self.cone_shift):
            out["cone_shift"] = self.cone_shift
        out["force_frame"] = self.force_frame
        out["net_torque_observable"] = self.net_torque_observable
        return out
