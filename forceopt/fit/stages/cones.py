"""Stage 5, the cone stage: the refinement rounds solve without the cone penalty (its kinks stall
least_squares), so a split they leave outside the friction cones is moved in here: first to the
nearest split inside them with the same frame-start wrench (:func:`split_into_cones`), then by a
continuation in the penalty weight, each step kept only within a keypoint budget."""

from __future__ import annotations

import dataclasses

import numpy as np

from forceopt.errors import ForceoptError
from forceopt.fit.result import net_force_shift
from forceopt.fit.stages.refine import Refinement
from forceopt.fit.stages.state import finite, mask, residual_rms
from forceopt.fit.verdict import residual_above_bound
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.metrics import cone_violation
from forceopt.wrench import contact_forces_to_wrench, distribute_wrench

CONE_STEPS = (1e-3, 1e-2, 1e-1, 1.0)  # the cone penalty's continuation (fractions of FitConfig.w_cone)
CONE_FIT_SLACK = 1.25  # the cone may cost the penalty-free fit's keypoint cost 25 % (plus ½σ² per coordinate)
# a looser tolerance for the cone solves: they move the split inside the grasp map's null space, where
# the penalty's kinks make least_squares crawl at the default
CONE_STEP_TOL = 1e-6
CONE_TARGET_MG = 2e-3  # the continuation stops once every finger is this close to its cone (units of m|g|)
# px: ... plus ½σ² per coordinate, σ at least this (scales.SIGMA_FLOOR_PX), not the prior's 0.5 px floor:
# on clean data a small keypoint RMS is already a large net-force error, so there the cone may cost
# almost nothing
CONE_SIGMA_MIN_PX = 1e-3
# after the clean-data continuation the cone stage may move the net force by this much (a fifth of
# issue 23's 0.5 % bar for clean data): the penalty-free fit's is then exact where the keypoints see it
CLEAN_CONE_SHIFT = 1e-3


def cone_stage(r: Refinement) -> None:
    """Moves ``r.solution`` into the friction cones where a step fits the budget; sets ``r.free_net``.

    Budget: CONE_FIT_SLACK × the penalty-free keypoint cost plus ½σ² per coordinate; after the clean
    continuation σ is the residual (σ̂ then did not measure the annotations' noise) and the net force
    may move by at most CLEAN_CONE_SHIFT (the weak priors no longer hold what sparse frames leave
    unobserved). A step over budget is not kept; if none is, the verdict reports the violation."""
    cfg, seq_all, normals_obj, sigma = r.cfg, r.seq_all, r.normals_obj, r.scales.noise.sigma_px
    res, objective, problem, value = r.solution.res, r.solution.objective, r.solution.problem, r.solution.value
    seq = mask(seq_all, r.keep)
    free_net = value.params.forces.sum(1)
    r.free_net = free_net
    n_obs = 2 * int(seq.visible[1:].sum())
    fit_free = dict(value.term_costs()).get("reprojection", 0.0)  # the penalty-free fit, px²
    sigma_budget = min(sigma, residual_rms(problem.reprojection().project(value.trajectory.states), seq)) \
        if r.clean else sigma
    budget = CONE_FIT_SLACK * fit_free + 0.5 * n_obs * max(sigma_budget, CONE_SIGMA_MIN_PX) ** 2

    def fits(v) -> bool:  # v: ObjectiveValue; within the keypoint budget (and the clean net-force bound)
        return (dict(v.term_costs()).get("reprojection", np.inf) <= budget
                and not (r.clean and net_force_shift(v.params.forces, free_net) > CLEAN_CONE_SHIFT))

    def inside(v) -> bool:  # every finger within CONE_TARGET_MG·m|g| of its cone
        return not (cone_violation(v.params.forces, normals_obj, v.trajectory.states[:-1, 3:7], cfg.mu)
                    > CONE_TARGET_MG * r.scales.force_N)

    def explains(v) -> bool:
        # the verdict's own bound on the residual RMS per coordinate, from the residuals themselves (the
        # Cauchy cost hides large ones)
        rms = residual_rms(problem.reprojection().project(v.trajectory.states), seq)
        return not residual_above_bound(rms, sigma)

    anchor = None  # the cone stage's minimum-norm target (None: force_reference, as elsewhere)
    # only for a fit that explains its annotations: the re-split carries the fitted wrench, and a wrong
    # wrench held inside the cones is a large, wrong squeeze
    if cfg.w_cone > 0 and not inside(value) and explains(value):
        # The re-split keeps each frame-start wrench. Body-frame forces turn with the object, so that
        # wrench is all the motion depends on and the trajectory stays as it is; world-frame forces are
        # held while the lever arms turn, so the squeeze adds a small torque and the budget decides.
        resplit = split_into_cones(value.params.forces, value.trajectory.states, value.params.contacts,
                                   normals_obj, cfg.mu)
        x = None if resplit is None else objective.layout.x_from(resplit, value.params.velocity0)
        moved = None if x is None else objective.evaluate(x, jacobian=False)
        if cfg.cone_anchor and r.force_reference is None:
            # The minimum-norm prior pulls towards the re-split, not towards zero: inside the cones the
            # fingers hold the load by friction, which takes normal force in proportion, so a pull on the
            # squeeze is a pull on the net force, which sparse noisy keypoints resist weakly. Even where
            # the re-split is over budget: it carries the wrench the penalty-free rounds fitted.
            anchor = resplit
        if moved is not None and finite(moved) and fits(moved):
            res, value = dataclasses.replace(res, x=x, cost=float(sum(moved.term_costs().values()))), moved
            # Then one solve with the full penalty from there (inside the cones its kinks are inactive):
            # the penalty-free rounds can stop in a poorer minimum with the squeeze adrift along its flat
            # null space. Kept when it stays inside the cones and within the budget.
            solved = r.solve(seq, value.params.forces, reference=anchor, w_smooth=problem.w_smooth,
                             w_cone=cfg.w_cone, tol=max(cfg.tol, CONE_STEP_TOL))
            if solved is not None and fits(solved.value) and inside(solved.value):
                res, objective, problem, value = solved.res, solved.objective, solved.problem, solved.value
            res = dataclasses.replace(res, message=f"{res.message}; split moved into the friction cones")
    # the continuation, each step from the last kept
    for w_cone in (cfg.w_cone * f for f in CONE_STEPS) if cfg.w_cone > 0 else ():
        if inside(value):
            break
        solved = r.solve(seq, value.params.forces, reference=anchor, w_smooth=problem.w_smooth,
                         w_cone=w_cone, tol=max(cfg.tol, CONE_STEP_TOL))
        if solved is None or not fits(solved.value):
            continue  # the next, stiffer weight from the last step kept (it may find a better way in)
        res, objective, problem, value = solved.res, solved.objective, solved.problem, solved.value
    r.solution = dataclasses.replace(r.solution, res=res, objective=objective, problem=problem, value=value)


def split_into_cones(forces: np.ndarray, states: np.ndarray, contacts: np.ndarray, normals_obj: np.ndarray,
                     mu: float) -> np.ndarray | None:
    """(T−1, K, 3) world forces, N: the split nearest to ``forces`` with every finger inside its cone and
    each frame's wrench at the frame's start rotation unchanged (:func:`forceopt.wrench.distribute_wrench`
    with the forces as reference); None when no such split exists or the SOCP fails.

    states (T, 13) the fit's trajectory; contacts (K, 3) and normals_obj (K, 3) object frame."""
    R = unitquat_to_rotmat(states[:-1, 3:7])  # (T−1, 3, 3)
    lever = np.einsum("tij,kj->tki", R, contacts)
    normals = np.einsum("tij,kj->tki", R, normals_obj)
    try:
        sol = distribute_wrench(contact_forces_to_wrench(forces, lever), lever, normals, mu=mu, reference=forces)
    except ForceoptError:
        return None
    return sol.forces if sol.feasible else None
