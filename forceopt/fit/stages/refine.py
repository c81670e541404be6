"""Stage 4, the refinement rounds (``FitConfig.refine``). From the full solve's basin the reprojection
loss can turn redescending (Cauchy); annotations are judged against the fitted trajectory, because the
per-frame pose test cannot judge a frame of 4 points and a click that pulls its frame's pose can make a
good point look worst; the smoothness weight is re-chosen by the marginal likelihood
(:mod:`forceopt.fit.evidence`). On noise-free data the prior weights are then cut step by step
(``clean_steps``): weights floored at ``SIGMA_PRIOR_MIN_PX`` bias forces that change fast."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.fit.config import FitConfig, LambdaRule
from forceopt.fit.evidence import EvidenceChoice, choose_smoothness
from forceopt.fit.scales import (
    OUTLIER_MIN_PX,
    OUTLIER_SIGMAS,
    SIGMA_PRIOR_MIN_PX,
    NoiseEstimate,
    ProblemScales,
)
from forceopt.fit.solvers.result import FAILED
from forceopt.fit.stages.solve import full_solve
from forceopt.fit.stages.state import FitState, Problem, Solution, finite, mask, refines, residual_rms
from forceopt.fit.verdict import LOW_RESIDUAL
from forceopt.objects.surface import closest_surface_points

REFINE_ROUNDS = 4
REFINE_LOSS = "cauchy"  # redescending: safe once the full solve has put the fit in its basin
MAX_OUTLIER_SHARE = 0.1  # more annotations than this far from the fit: the fit is off, not the clicks
# The clean-data continuation (FitConfig.clean_steps): both prior weights cut by CLEAN_STEP per step, each
# solve to CLEAN_TOL within CLEAN_MAX_ITER, tighter than the defaults because the weak prior leaves
# directions of small curvature that a looser solve stops early on
CLEAN_STEP = 1e-2
CLEAN_TOL = 1e-12
CLEAN_MAX_ITER = 200


@dataclass
class Refinement:
    """What the refinement rounds, the clean-data continuation and the cone stage work on and hand on.

    ``seq_all``: every annotation, at the contacts the refinement holds; ``keep``: (T, N) bool, those
    fitted; ``cfg``: as configured (without ``fit_contacts``: the contacts are held); ``rcfg``: the
    refinement's problems (Cauchy loss, the magnitude weight they run at); ``solution``: the latest
    kept solve, its ``value`` the objective at its ``res.x``."""

    seq_all: Sequence
    keep: np.ndarray
    cfg: FitConfig
    rcfg: FitConfig
    model: object
    force_reference: np.ndarray | None
    scales: ProblemScales
    normals_obj: np.ndarray
    velocity0: np.ndarray
    solution: Solution
    w_smooth: float
    evidence: EvidenceChoice | None = None
    iterations: int = 0
    clean: bool = False  # the clean-data continuation ran
    free_net: np.ndarray | None = None  # (T−1, 3) N, the penalty-free rounds' net force

    def solve(self, seq: Sequence, forces: np.ndarray, reference: np.ndarray | None = None,
              **weights) -> Solution | None:
        """The refinement's problem with ``weights`` (FitConfig fields) solved from ``forces``; None when
        it fails or ends non-finite. ``reference``: the minimum-norm prior's (T−1, K, 3) target instead
        of ``force_reference``."""
        p = Problem(seq, dataclasses.replace(self.rcfg, **weights), self.model,
                    self.force_reference if reference is None else reference, self.scales)
        r, o, it = full_solve(p, forces, seq.contacts, self.normals_obj, self.velocity0)
        self.iterations += it
        v = o.evaluate(r.x, jacobian=False)
        return None if r.status == FAILED or not finite(v) else Solution(r, o, p, v)


def refinement_start(state: FitState) -> Refinement | None:
    """The refinement's start from the full solve, or None where it does not run (off, IPOPT, a failed
    or non-finite solve, a failed solve at the fitted contacts)."""
    sol, cfg = state.solution, state.cfg
    if not (refines(cfg) and sol.res.status != FAILED and finite(sol.value)):
        return None
    seq_all, normals, start = state.seq_all, state.normals_obj, Solution(sol.res, sol.objective, sol.problem)
    if cfg.fit_contacts:
        # the refinement holds the contacts the contact solve found, so that its outlier test judges one
        # model, not one whose contacts move with the points it keeps
        contacts = sol.value.params.contacts
        seq_all = dataclasses.replace(state.seq_all, contacts=contacts)
        cfg = dataclasses.replace(cfg, fit_contacts=False)
        normals = closest_surface_points(state.seq_all.object, contacts).normals
        problem = Problem(dataclasses.replace(state.seq, contacts=contacts), dataclasses.replace(cfg, w_cone=0.0),
                          state.model, state.force_reference, state.scales)
        res, objective, it = full_solve(problem, sol.value.params.forces, contacts, normals, state.velocity0)
        state.iterations += it
        if res.status == FAILED or not finite(objective.evaluate(res.x, jacobian=False)):
            return None  # the contact fit is kept unrefined
        start = Solution(res, objective, problem)
    return Refinement(seq_all=seq_all, keep=state.seq.visible.copy(), cfg=cfg,
                      rcfg=dataclasses.replace(cfg, robust_loss=REFINE_LOSS, w_magnitude=start.problem.w_mag),
                      model=state.model, force_reference=state.force_reference, scales=state.scales,
                      normals_obj=normals, velocity0=state.velocity0, solution=start,
                      w_smooth=start.problem.w_smooth)


def refine_rounds(r: Refinement) -> None:
    """≤ REFINE_ROUNDS rounds, each: (1) with ``lambda_rule="evidence"`` (and σ̂ above its floor) the
    smoothness weight maximising the marginal likelihood at the current solution; (2) a solve from the
    current forces with that weight; (3) annotations set aside before but within
    thr = max(OUTLIER_SIGMAS·√2·σ̂, OUTLIER_MIN_PX) of the solution's keypoints come back, and those
    beyond both thr and half the worst error go (unless more than MAX_OUTLIER_SHARE of all would be
    aside: a drifted fit, not bad clicks). Stops when the weight moves by < 2× and the set aside stays."""
    cfg, scales, seq_all = r.cfg, r.scales, r.seq_all
    sigma = scales.noise.sigma_px
    # σ̂ floored as the prior weights are: at σ̂'s own floor (noise-free data) any residual the solver
    # leaves looks like a large misfit, and the evidence would drive the prior to nothing
    sigma_prior = max(sigma, SIGMA_PRIOR_MIN_PX)
    # noise-free data carry no evidence about the prior: the data pin every observable direction and
    # the prior only fills the rest, which the fixed weight does well
    evidence_rule = (LambdaRule(cfg.lambda_rule) is LambdaRule.EVIDENCE and cfg.w_smooth is None
                     and not scales.noise.at_floor)
    thr = max(OUTLIER_SIGMAS * np.sqrt(2.0) * sigma, OUTLIER_MIN_PX)
    for _ in range(REFINE_ROUNDS):
        res, objective, w_smooth = r.solution.res, r.solution.objective, r.w_smooth
        if evidence_rule and w_smooth > 0:
            value = objective.evaluate(res.x, jacobian=True)
            choice = choose_smoothness(value, objective.layout.d_params(res.x), w_smooth, sigma_prior,
                                       scales.force_N)
            if choice is not None:
                r.evidence, w_new = choice, choice.w_smooth
            else:
                w_new = w_smooth
        else:
            w_new = w_smooth
        seq = mask(seq_all, r.keep)
        solved = r.solve(seq, objective.evaluate(res.x, jacobian=False).params.forces, w_smooth=w_new, w_cone=0.0)
        if solved is None:
            break
        moved_w = not (0.5 <= (w_new / w_smooth if w_smooth > 0 else 1.0) <= 2.0)
        r.solution, r.w_smooth = solved, w_new
        px = solved.problem.reprojection().project(solved.value.trajectory.states)
        err = np.linalg.norm(np.nan_to_num(px - seq_all.keypoints_px), axis=-1)
        # the gross ones first (beyond half the worst): an unconverged first solve leaves good points a
        # few px off too, and they come back in the next round once the far clicks stop pulling
        far = seq_all.visible & (err > max(thr, 0.5 * float(np.max(np.where(seq_all.visible, err, 0.0)))))
        proposal = seq_all.visible & ~far & ((err <= thr) | r.keep)
        proposal[0] = seq_all.visible[0]  # frame 0 is the given state's, not the fit's
        dropped = int(seq_all.visible.sum() - proposal.sum())
        changed = dropped <= MAX_OUTLIER_SHARE * seq_all.visible.sum() and not np.array_equal(proposal, r.keep)
        if changed and proposal[1:].any():
            r.keep = proposal
        elif not moved_w:
            break


def clean_continuation(r: Refinement) -> None:
    """On annotations better than the σ floor the weights were scaled with (noise-free data), both prior
    weights cut by CLEAN_STEP per step from the floored fit (its basin), each solve from the last kept,
    while the keypoint cost falls: the floored weights bias forces that change fast, worst at the clip's
    last frames, which only one frame's keypoints pin. Sets ``r.clean``; leaves ``r.solution.value``
    the fit as it stands."""
    sol = r.solution
    value = sol.objective.evaluate(sol.res.x, jacobian=False)  # the fit as it stands, for the steps below
    r.solution = dataclasses.replace(sol, value=value)
    r.clean = clean_continuation_runs(r.cfg, r.scales.noise, residual_rms(
        sol.problem.reprojection().project(value.trajectory.states), mask(r.seq_all, r.keep)))
    if not r.clean:
        return
    cost_now = dict(value.term_costs()).get("reprojection", np.inf)
    for _ in range(int(r.cfg.clean_steps)):
        solved = r.solve(mask(r.seq_all, r.keep), r.solution.value.params.forces,
                         w_smooth=r.w_smooth * CLEAN_STEP, w_magnitude=r.rcfg.w_magnitude * CLEAN_STEP,
                         w_cone=0.0, tol=min(r.cfg.tol, CLEAN_TOL), max_iter=max(r.cfg.max_iter, CLEAN_MAX_ITER))
        cost = np.inf if solved is None else dict(solved.value.term_costs()).get("reprojection", np.inf)
        if not cost < cost_now:
            break
        r.solution, r.w_smooth, cost_now = solved, r.w_smooth * CLEAN_STEP, cost
        r.rcfg = dataclasses.replace(r.rcfg, w_magnitude=r.rcfg.w_magnitude * CLEAN_STEP)  # the cone stage's too


def clean_continuation_runs(cfg: FitConfig, noise: NoiseEstimate, residual_rms_px: float) -> bool:
    """Whether the clean-data continuation runs (``FitConfig.clean_steps``): σ̂ is below the prior
    weights' floor (``SIGMA_PRIOR_MIN_PX``) and either at its own floor (the per-frame poses fit
    exactly) or above twice the fit's residual RMS: the annotations are explained better than their
    estimated noise allows, so σ̂ picked up something else (e.g. the track estimate's motion curvature on
    a clip of 3-point frames). Real noise of a few tenths of a pixel leaves a residual near σ̂ and keeps
    the floored weights. Only for the data-driven weights: explicit ones (``w_smooth``,
    ``w_magnitude``) and ``lambda_rule="fixed"`` are kept as given."""
    if not cfg.clean_steps or not noise.sigma_px < SIGMA_PRIOR_MIN_PX:
        return False
    if cfg.w_smooth is not None or cfg.w_magnitude is not None or LambdaRule(cfg.lambda_rule) is LambdaRule.FIXED:
        return False
    return bool(noise.at_floor or residual_rms_px < LOW_RESIDUAL * noise.sigma_px)
