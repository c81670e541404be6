"""The values the fit's stages hand each other: the per-problem cost pieces (:class:`Problem`), one
solve's outcome (:class:`Solution`) and the fit as it stands (:class:`FitState`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError
from forceopt.fit.cone import ComponentForces, PyramidForces, SmoothConeForces
from forceopt.fit.config import ConeMode, FitConfig, Solver
from forceopt.fit.costs import ConePenalty, ContactAnchor, MagnitudePrior, ReprojectionTerm, SmoothnessPrior
from forceopt.fit.costs.cone_penalty import build_cone_penalty
from forceopt.fit.costs.reprojection import build_projection
from forceopt.fit.evidence import EvidenceChoice
from forceopt.fit.objective import Objective, ObjectiveValue
from forceopt.fit.scales import NoiseEstimate, ProblemScales
from forceopt.fit.solvers.result import SolverResult
from forceopt.sim import SimConfig


class Problem:
    """The pieces of one sequence's objective, rebuilt for each window, layout or contact set."""

    def __init__(self, seq: Sequence, cfg: FitConfig, model, force_reference: np.ndarray | None = None,
                 scales: ProblemScales | None = None):
        self.seq, self.cfg, self.model = seq, cfg, model
        self.force_reference = force_reference
        self.scales = scales
        self.w_mag, self.w_smooth = cfg.weights(scales)
        self.robust_scale_px = cfg.robust_scale(scales.noise.sigma_px if scales is not None else 0.0)
        # CasADi functions shared by every window's terms: building them costs ~10 ms each
        self.projection = build_projection(seq.camera, seq.object.keypoints)
        self.cone_fn = build_cone_penalty(cfg.mu, cfg.cone_width)

    def reprojection(self, t0: int = 0, t1: int | None = None) -> ReprojectionTerm:
        """The keypoint term over frames t0..t1 (default: the whole sequence)."""
        seq, cfg = self.seq, self.cfg
        t1 = seq.n_frames - 1 if t1 is None else t1
        return ReprojectionTerm(seq.camera, seq.object.keypoints, seq.keypoints_px[t0:t1 + 1],
                                seq.visible[t0:t1 + 1], cfg.robust_loss, self.robust_scale_px,
                                projection=self.projection)

    def terms(self, t0: int, t1: int, contacts: np.ndarray, normals_obj: np.ndarray, penalty: bool) -> list:
        """Cost terms over frames t0..t1 (keypoints of t0+1..t1 are fitted)."""
        seq, cfg = self.seq, self.cfg
        terms = [self.reprojection(t0, t1),
                 MagnitudePrior(self.w_mag, None if self.force_reference is None else self.force_reference[t0:t1])]
        if self.w_smooth > 0 and t1 - t0 >= 2:
            terms.append(SmoothnessPrior(self.w_smooth, cfg.smooth_frame))
        if cfg.fit_contacts and t1 - t0 == seq.n_frames - 1:
            terms.append(ContactAnchor(cfg.w_contact, seq.contacts))
        if penalty:
            terms.append(ConePenalty(cfg.w_cone, normals_obj, cfg.mu, cfg.cone_width, fn=self.cone_fn))
        return terms

    def force_param(self, normals_world: np.ndarray, constrained_by_solver: bool):
        cfg = self.cfg
        mode = ConeMode(cfg.cone)
        if constrained_by_solver or mode is ConeMode.PENALTY:
            return ComponentForces(normals_world, cfg.mu)
        if mode is ConeMode.SMOOTH:
            return SmoothConeForces(normals_world, cfg.mu)
        return PyramidForces(normals_world, cfg.mu, cfg.pyramid_sides)


@dataclass
class Solution:
    """One full solve: the solver's result, its objective and problem, and ``value``, the objective at
    ``res.x`` (None where the caller has not evaluated it yet)."""

    res: SolverResult
    objective: Objective
    problem: Problem
    value: ObjectiveValue | None = None


@dataclass
class FitState:
    """One fit as it stands between stages (:mod:`forceopt.fit.stages`).

    ``seq_all`` is the sequence as given, ``seq`` the annotations fitted (outliers set aside);
    ``solution`` the latest kept solve, None before the full solve."""

    seq_all: Sequence
    seq: Sequence
    cfg: FitConfig
    force_reference: np.ndarray | None
    force_frame: str
    config: SimConfig
    model: object
    normals_obj: np.ndarray  # (K, 3) object frame, at the given contacts
    velocity0: np.ndarray  # (6,) the initial velocity the solves start from
    noise: NoiseEstimate
    scales: ProblemScales
    n_annotated: int
    weight_N: float
    problem: Problem
    init_forces: np.ndarray  # (T−1, K, 3) N, the initialisation the warm start starts from
    init_states: np.ndarray | None
    kp_init: float  # px, the initialisation's keypoint error, simulated
    t_start: float
    t_init: float = float("nan")
    t_warm: float = float("nan")
    t_solve: float = float("nan")
    notes: list[str] = field(default_factory=list)
    warm_evals: int = 0
    iterations: int = 0
    solution: Solution | None = None
    evidence: EvidenceChoice | None = None
    free_net: np.ndarray | None = None  # (T−1, 3) N, the net force before the cone stage


def finite(value: ObjectiveValue) -> bool:
    """The solution's trajectory and forces are finite."""
    return bool(np.isfinite(value.trajectory.states).all() and np.isfinite(value.params.forces).all())


def mask(seq: Sequence, keep: np.ndarray) -> Sequence:
    """``seq`` with only the ``keep`` (T, N) annotations."""
    return dataclasses.replace(seq, visible=keep, keypoints_px=np.where(keep[..., None], seq.keypoints_px, np.nan))


def residual_rms(sim_px: np.ndarray, seq: Sequence) -> float:
    """px: RMS per coordinate of simulated (T, N, 2) minus annotated keypoints over the visible ones of
    frames 1..T−1 (frame 0 is the given state's); NaN when none is visible."""
    resid = (sim_px - seq.keypoints_px)[1:][seq.visible[1:]]  # (n, 2)
    return float(np.sqrt(np.mean(resid ** 2))) if resid.size else float("nan")


def refines(cfg: FitConfig) -> bool:
    """Whether the refinement stage runs: with least_squares, through either frame model, contacts given
    or fitted, so every ``forceopt fit`` entry point is the same estimator. IPOPT keeps its cone as
    constraints and needs explicit weights, so it is left out (an expert option, :class:`FitConfig`)."""
    return cfg.refine and Solver(cfg.solver) is Solver.SCIPY


def check_sequence(seq: Sequence) -> None:
    if not seq.visible.any():
        raise ForceoptError(f"sequence {seq.id}: no keypoint is visible in any frame; nothing to fit")
    if not seq.visible[1:].any():
        raise ForceoptError(f"sequence {seq.id}: no keypoint is visible after the first frame; nothing to fit")
