"""``fit_sequence``: one sequence's forces (and optionally contacts, initial velocity) by trajectory
optimisation through the simulator.

Stages:
1. **Initialisation** (:mod:`forceopt.fit.init`): PnP poses → implied net wrench → minimum-norm
   friction-cone split; if simulating the static wrench's split (−m g, no torque) reproduces the
   keypoints better (noisy poses make the implied accelerations useless), that is the start instead.
   ``kp_error_init_px`` measures how far the start alone gets when simulated.
2. **Warm start** (``FitConfig.warm_start``): frame after frame, the forces of frames t..t+w−1
   (w = ``warm_window``) are fitted to the keypoints of frames t+1..t+w from the simulated state at t
   (robust reprojection + the priors + the cone penalty) and the first is kept. Single shooting over
   the whole clip is strongly nonlinear in the torque — a wrong early torque spins the object and
   every later frame with it — and this puts the full problem in its basin.
3. **Full solve**: all frames at once with the chosen solver (SciPy least_squares or CasADi/IPOPT)
   through the chosen frame model (the exact CasADi model or FD-PyBullet). The friction cone moves with the
   object: least_squares' penalty uses the simulated rotations directly; IPOPT's (and the
   pyramid's / smooth map's) normals are taken at a reference trajectory, re-linearised at the
   solution until the rotations change by < 1e-10 (≤ 3 rounds).
With ``fit_velocity`` an extra stage runs before 2: a warm start and a full solve *without* cones
estimating v0 (the cone's kinks stall that). With free per-frame forces v0 is **not observable** from
the keypoints: a v0 offset δ and force changes m·δ_t/(c·Δt), δ_{t+1} = δ_t(1 − 1/c), c = (n+1)/(2n),
reproduce every frame's pose exactly (``tests/fit/test_observability.py``), so only the priors decide
it. Measured on the 30 benchmark clips from the reader's initial state (whose v0 comes from three poses
under the same constant-force assumption): clean data, smooth prior — median |v0 error| 0.0039 given
vs 0.0090 fitted, net-force error 0.07 % vs 2.8 %, one fit failed; 3 px noise, smooth (10) with the
batch caps — 0.0039 vs 1.29, net force 13 % vs 59 %, two failed. So it is off by default: the initial
state is taken as given, as in the paper.
4. **Refinement** (``FitConfig.refine``, default on; ≤ ``REFINE_ROUNDS`` rounds from the solution, see
   :func:`_refine`): the reprojection loss turns redescending (Cauchy, safe now that the start is in
   the basin), annotations are judged against the *fitted trajectory* — far from it: set aside; near
   it: restored (the per-frame PnP test of :mod:`forceopt.fit.scales` cannot judge a frame with 4
   points, and a click that pulls its frame's pose can make a good point look worst) — and the
   smoothness weight is re-chosen by the marginal likelihood (:mod:`forceopt.fit.evidence`) at σ̂
   (floored at 0.5 px, as the first solve's weights). On annotations better than that floor (noise-free
   data, :func:`_clean_continuation`) both prior weights are then cut, 100× at a time (``clean_steps``),
   each solve from the last: the floored weights bias forces that change fast (results/fit_short_clips.md).
   A split left outside the friction cones is then
   moved in: first to the nearest split inside them with the same frame-start wrench (exact for
   body-frame forces, :func:`_split_into_cones`), else by a continuation of the cone penalty; in those
   solves the minimum-norm prior pulls towards that re-split, not towards zero (``cone_anchor``).
5. With ``fit_contacts``: the contacts move in their tangent planes during a solve, are then projected
   onto the mesh, and the solve is repeated from there (≤ 3 rounds), so they end on the surface; the
   refinement (4) then runs with the contacts held where they ended. Every frame model (CasADi,
   FD-PyBullet) runs the refinement; IPOPT (``solver="casadi"``, not a CLI choice) does not.
6. **Rescue** (``FitConfig.rescue``, default on; :func:`_rescue`): a fit that does not explain its
   annotations (residual RMS above the verdict's 3·max(σ̂, 1 px)) is fitted again from the start
   without the clicks their own keypoint tracks reject (:func:`forceopt.fit.scales.track_outliers`),
   and the refit kept when its residual is lower: a few clicks in frames of 3–4 points, which no pose
   can judge, pull single shooting into a wrong basin that the refinement cannot leave.

Which prior split the net wrench between the fingers is recorded in the result (``config.prior``);
only the net wrench is observable (DESIGN.md §7).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError
from forceopt.fit.cone import ComponentForces, PyramidForces, SmoothConeForces, tangent_basis, world_normals
from forceopt.fit.config import ConeMode, FitConfig, LambdaRule, SimModel, Solver
from forceopt.fit.costs import ConePenalty, ContactAnchor, MagnitudePrior, ReprojectionTerm, SmoothnessPrior
from forceopt.fit.costs.cone_penalty import build_cone_penalty
from forceopt.fit.costs.reprojection import build_projection
from forceopt.fit.evidence import choose_smoothness
from forceopt.fit.init import initialise
from forceopt.fit.objective import Objective
from forceopt.fit.result import FitResult, Timings, net_force_shift
from forceopt.fit.scales import (
    OUTLIER_MIN_PX,
    OUTLIER_SIGMAS,
    SIGMA_PRIOR_MIN_PX,
    NoiseEstimate,
    ProblemScales,
    estimate_noise_px,
    track_outliers,
)
from forceopt.fit.solvers import solve_casadi, solve_scipy
from forceopt.fit.solvers.result import CONVERGED, FAILED, SolverResult
from forceopt.fit.trajectory import simulate
from forceopt.fit.uncertainty import wrench_uncertainty
from forceopt.fit.variables import PhysicalParams, VariableLayout
from forceopt.fit.verdict import LOW_RESIDUAL, judge, residual_above_bound
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.metrics import cone_violation, ground_truth_metrics, kp_error_px
from forceopt.objects.surface import closest_surface_points
from forceopt.sim import SimConfig, make_simulator
from forceopt.sim.finite_diff import FDSteps
from forceopt.wrench import contact_forces_to_wrench, distribute_wrench

MAX_ROUNDS = 3
WARM_TOL = 1e-6  # per-frame problems: a start for the full solve, not the answer
WARM_PENALTY = True  # per-frame fits keep the cone too: a free split would start the full solve far outside it
ROTATION_TOL = 1e-10  # quaternion distance below which a re-linearisation changes nothing
REFINE_ROUNDS = 4
REFINE_LOSS = "cauchy"
CONE_STEPS = (1e-3, 1e-2, 1e-1, 1.0)  # the cone penalty's continuation (fractions of FitConfig.w_cone)
CONE_FIT_SLACK = 1.25  # the cone may cost the penalty-free fit's keypoint cost 25 % (plus ½σ² per coordinate)
CONE_STEP_TOL = 1e-6
CONE_TARGET_MG = 2e-3  # the continuation stops once every finger is this close to its cone (units of m|g|)
CONE_SIGMA_MIN_PX = 1e-3  # px: ... plus ½σ² per coordinate, σ at least this: scales.SIGMA_FLOOR_PX, the
# clean-data budget. On clean data 0.01 px of keypoint RMS is already ~1 % of net force: at 0.1 px the cone
# stage took a clean duck clip from 0.07 % to 22 %, at 0.01 px a skillet clip from 0.07 % to 0.76 %
# (results/fit_short_clips.md)
MAX_OUTLIER_SHARE = 0.1  # more annotations than this far from the fit: the fit is off, not the clicks
# The clean-data continuation (FitConfig.clean_steps): both prior weights cut by CLEAN_STEP per step, each
# solve to CLEAN_TOL within CLEAN_MAX_ITER: the weak prior leaves directions of small curvature, which the
# default 1e-8 / 50 stops early on (measured on a clean duck clip at λ = 1: 1.40 % vs 0.97 % in net force)
CLEAN_STEP = 1e-2
CLEAN_TOL = 1e-12
CLEAN_MAX_ITER = 200
CLEAN_CONE_SHIFT = 1e-3  # ... after which the cone stage may move the net force by this much (a fifth of
# issue 23's 0.5 % bar for clean data): the penalty-free fit's is then exact where the keypoints see it


def make_frame_model(cfg: FitConfig, obj, config: SimConfig):
    """The frame model ``cfg.sim`` names, from :func:`forceopt.sim.make_simulator`: "casadi" is the
    CasADi backend's exact model, "pybullet" PyBullet with the paper's central differences."""
    if SimModel(cfg.sim) is SimModel.CASADI:
        return make_simulator("casadi").frame_model(obj, config)
    return make_simulator("pybullet").frame_model(
        obj, config, FDSteps(cfg.fd_state_step, cfg.fd_force_step, cfg.fd_contact_step))


def _check_sequence(seq: Sequence) -> None:
    if not seq.visible.any():
        raise ForceoptError(f"sequence {seq.id}: no keypoint is visible in any frame; nothing to fit")
    if not seq.visible[1:].any():
        raise ForceoptError(f"sequence {seq.id}: no keypoint is visible after the first frame; nothing to fit")


class _Problem:
    """The pieces of one sequence's objective, rebuilt for each window, layout or contact set."""

    def __init__(self, seq: Sequence, cfg: FitConfig, model, force_reference: np.ndarray | None = None,
                 scales: ProblemScales | None = None):
        self.seq, self.cfg, self.model = seq, cfg, model
        self.force_reference = force_reference
        self.scales = scales
        self.w_mag, self.w_smooth = cfg.weights(scales)
        self.robust_scale_px = cfg.robust_scale(scales.noise.sigma_px if scales is not None else 0.0)
        # CasADi functions shared by every window's terms (building them costs ~10 ms each).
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


def _warm_start(problem: _Problem, forces0: np.ndarray, contacts: np.ndarray, normals_obj: np.ndarray,
                velocity0: np.ndarray, penalty: bool) -> tuple[np.ndarray, int]:
    """Frame-by-frame fit (pipeline stage 2); returns forces (T−1, K, 3) and the evaluations used."""
    seq, model = problem.seq, problem.model
    forces = forces0.copy()
    state = seq.state0.copy()
    state[7:13] = velocity0
    evals = 0
    for t in range(seq.n_frames - 1):
        if not np.isfinite(state).all():  # a diverged frame: keep the initial guess for the rest
            break
        if not seq.visible[t + 1].any():  # nothing to fit against: keep the initial guess
            state = model.step(state, forces[t], contacts)
            continue
        w = min(problem.cfg.warm_window, seq.n_frames - 1 - t)  # frames t+1..t+w judge F_t..F_{t+w−1}
        nw = world_normals(np.tile(state[3:7], (w, 1)), normals_obj)
        layout = VariableLayout(ComponentForces(nw, problem.cfg.mu), contacts, None, state[7:13].copy(), False)
        terms = problem.terms(t, t + w, contacts, normals_obj, penalty)
        if t > 0 and problem.cfg.w_warm_smooth > 0:  # damp frame-to-frame jumps (noise, see config)
            terms.append(MagnitudePrior(problem.cfg.w_warm_smooth, np.repeat(forces[t - 1:t], w, 0),
                                        name="warm_smooth"))
        objective = Objective(model, state, layout, terms, eager_jacobian=model.name == "casadi")
        cap = problem.cfg.warm_max_iter or problem.cfg.max_iter
        res = solve_scipy(objective, layout.x_from(forces[t:t + w]), max_iter=cap, tol=WARM_TOL)
        evals += res.n_evaluations
        window = layout.params(res.x).forces
        nxt = model.step(state, window[0], contacts) if np.isfinite(res.cost) else None
        if nxt is not None and np.isfinite(nxt).all():
            forces[t:t + w] = window  # commit F_t; the rest starts the next window
            state = nxt
        else:
            state = model.step(state, forces[t], contacts)
    return forces, evals


def _solve(problem: _Problem, forces: np.ndarray, contacts: np.ndarray, normals_obj: np.ndarray,
           velocity0: np.ndarray, constrained: bool = True) -> tuple[SolverResult, Objective, int]:
    """A full solve (all frames); ``constrained``: with the configured solver and its cone handling
    (normals re-linearised as needed), else least_squares without cones."""
    seq, cfg, model = problem.seq, problem.cfg, problem.model
    use_casadi = constrained and Solver(cfg.solver) is Solver.CASADI
    penalty = constrained and not use_casadi and ConeMode(cfg.cone) is ConeMode.PENALTY
    tangents = tangent_basis(normals_obj) if cfg.fit_contacts else None
    ref = simulate(model, seq.state0, PhysicalParams(forces, contacts, velocity0)).states
    iterations = 0
    if not np.isfinite(ref).all():
        ref = np.tile(seq.state0, (seq.n_frames, 1))  # normals of the start pose; the solve will fail or fix it
    for _ in range(MAX_ROUNDS):
        nw = world_normals(ref[:-1, 3:7], normals_obj)
        fparam = problem.force_param(nw, use_casadi) if constrained else ComponentForces(nw, cfg.mu)
        layout = VariableLayout(fparam, contacts, tangents, velocity0, cfg.fit_velocity)
        objective = Objective(model, seq.state0, layout,
                              problem.terms(0, seq.n_frames - 1, contacts, normals_obj, penalty),
                              eager_jacobian=model.name == "casadi")
        x0 = layout.x_from(forces, velocity0)
        if use_casadi:
            res = solve_casadi(objective, x0, nw.reshape(-1, 3), cfg.mu, max_iter=cfg.max_iter, tol=cfg.tol)
        else:
            res = solve_scipy(objective, x0, max_iter=cfg.max_iter, tol=cfg.tol)
        iterations += res.iterations
        if res.status == FAILED:
            return res, objective, iterations
        value = objective.evaluate(res.x, jacobian=False)
        forces, velocity0 = value.params.forces, value.params.velocity0
        contacts = value.params.contacts
        states = value.trajectory.states
        moved = float(np.max(1.0 - np.einsum("ti,ti->t", states[:-1, 3:7], ref[:-1, 3:7]) ** 2))
        ref = states
        if (penalty or not constrained) and not cfg.fit_contacts:
            break  # no normals to re-linearise (the penalty's follow the simulated rotations)
        if cfg.fit_contacts:
            sp = closest_surface_points(seq.object, contacts)
            contacts, normals_obj = sp.points, sp.normals
            tangents = tangent_basis(normals_obj)
            if float(sp.distances.max()) < 1e-9 and moved < ROTATION_TOL:
                break
        elif moved < ROTATION_TOL:
            break
    return res, objective, iterations


def _refines(cfg: FitConfig) -> bool:
    """Whether the refinement stage runs: with least_squares, through either frame model, contacts given
    or fitted (then it refines at the contacts the contact solve found, :func:`_fixed_contacts`), so every
    ``forceopt fit`` entry point is the same estimator. IPOPT keeps its cone as constraints and needs
    explicit weights, so it is left out (an expert option, :class:`FitConfig`)."""
    return cfg.refine and Solver(cfg.solver) is Solver.SCIPY


def _fixed_contacts(seq: Sequence, seq_all: Sequence, cfg: FitConfig, model, force_reference,
                    scales: ProblemScales, velocity0: np.ndarray, value):
    """With ``fit_contacts``: the refinement's start at the contacts the contact solve found, held fixed,
    so that its outlier test judges one model, not one whose contacts move with the points it keeps.

    ``seq``: the sequence fitted (``seq_all`` with the per-frame outliers set aside); ``value``: the
    contact solve's ObjectiveValue. Returns (start, iterations): ``start`` = (seq_all with those (K, 3)
    object-frame contacts, cfg without ``fit_contacts``, their normals, and the res, objective and
    problem of one solve from the found forces at them), the first arguments of :func:`_refine`; None
    when that solve fails or ends non-finite (the contact fit is then kept unrefined)."""
    contacts = value.params.contacts
    seq_fixed = dataclasses.replace(seq_all, contacts=contacts)
    cfg_fixed = dataclasses.replace(cfg, fit_contacts=False)
    normals = closest_surface_points(seq_all.object, contacts).normals
    problem = _Problem(dataclasses.replace(seq, contacts=contacts), dataclasses.replace(cfg_fixed, w_cone=0.0),
                       model, force_reference, scales)
    res, objective, it = _solve(problem, value.params.forces, contacts, normals, velocity0)
    if res.status == FAILED or not _finite(objective.evaluate(res.x, jacobian=False)):
        return None, it
    return (seq_fixed, cfg_fixed, normals, res, objective, problem), it


def _finite(value) -> bool:
    """The solution's trajectory and forces are finite (``value``: an ObjectiveValue)."""
    return bool(np.isfinite(value.trajectory.states).all() and np.isfinite(value.params.forces).all())


def _mask(seq: Sequence, keep: np.ndarray) -> Sequence:
    return dataclasses.replace(seq, visible=keep, keypoints_px=np.where(keep[..., None], seq.keypoints_px, np.nan))


def _refine(seq_all: Sequence, keep: np.ndarray, cfg: FitConfig, model, force_reference, scales: ProblemScales,
            normals_obj: np.ndarray, velocity0: np.ndarray, res: SolverResult, objective: Objective,
            problem: _Problem):
    """Pipeline stage 4: returns (res, objective, problem, keep, evidence, iterations, free_net); the
    inputs themselves when nothing changes or a round does not end finite. ``free_net``: (T−1, 3) N, the
    net force of the penalty-free rounds, before the cone stage moves the split.

    Each round: (1) with ``lambda_rule="evidence"`` (and σ̂ above its floor), the smoothness weight
    maximising the marginal likelihood at the current solution; (2) a solve from the current forces
    with the Cauchy loss and that weight; (3) annotations of ``seq_all`` set aside before but within
    thr = max(OUTLIER_SIGMAS·√2·σ̂, OUTLIER_MIN_PX) of the solution's keypoints come back, and those
    beyond both thr and half the worst error go (unless more than MAX_OUTLIER_SHARE of all would be
    aside: a drifted fit, not bad clicks). Stops when the weight moves by < 2× and the set aside stays
    the same."""
    sigma = scales.noise.sigma_px
    # the evidence at σ̂ floored as the prior weights are (scales.SIGMA_PRIOR_MIN_PX): at σ̂'s own floor
    # (noise-free data) any residual the solver leaves looks like 1000σ of misfit, and the evidence
    # then drives the prior to nothing — measured: ill-conditioned, at the iteration cap, 3 % off in
    # net force where the floored weight gives 0.1 %
    sigma_prior = max(sigma, SIGMA_PRIOR_MIN_PX)
    # Noise-free data (σ̂ at its floor) carry no evidence about the prior: the data pin every observable
    # direction and the prior only fills the rest, which the fixed weight does well (measured on the
    # 8 clean benchmark clips: median net force 0.15 % fixed vs 0.45 % with the evidence's choice)
    evidence_rule = (LambdaRule(cfg.lambda_rule) is LambdaRule.EVIDENCE and cfg.w_smooth is None
                     and not scales.noise.at_floor)
    w_smooth, evidence, iterations = problem.w_smooth, None, 0
    thr = max(OUTLIER_SIGMAS * np.sqrt(2.0) * sigma, OUTLIER_MIN_PX)
    rcfg = dataclasses.replace(cfg, robust_loss=REFINE_LOSS, w_magnitude=problem.w_mag)

    def solve(seq: Sequence, forces: np.ndarray, reference: np.ndarray | None = None, **weights):
        """(iterations, (res, objective, problem, value) or None when it fails or ends non-finite): the
        refinement's problem with ``weights`` (FitConfig fields) solved from ``forces``; ``reference``:
        the minimum-norm prior's (T−1, K, 3) target instead of ``force_reference``."""
        p = _Problem(seq, dataclasses.replace(rcfg, **weights), model,
                     force_reference if reference is None else reference, scales)
        r, o, it = _solve(p, forces, seq.contacts, normals_obj, velocity0)
        v = o.evaluate(r.x, jacobian=False)
        return it, (None if r.status == FAILED or not _finite(v) else (r, o, p, v))

    for _ in range(REFINE_ROUNDS):
        if evidence_rule and w_smooth > 0:
            value = objective.evaluate(res.x, jacobian=True)
            choice = choose_smoothness(value, objective.layout.d_params(res.x), w_smooth, sigma_prior,
                                       scales.force_N)
            if choice is not None:
                evidence, w_new = choice, choice.w_smooth
            else:
                w_new = w_smooth
        else:
            w_new = w_smooth
        seq = _mask(seq_all, keep)
        it, solved = solve(seq, objective.evaluate(res.x, jacobian=False).params.forces, w_smooth=w_new, w_cone=0.0)
        iterations += it
        if solved is None:
            break
        moved_w = not (0.5 <= (w_new / w_smooth if w_smooth > 0 else 1.0) <= 2.0)
        (res, objective, problem, value), w_smooth = solved, w_new
        px = problem.reprojection().project(value.trajectory.states)
        err = np.linalg.norm(np.nan_to_num(px - seq_all.keypoints_px), axis=-1)
        # the gross ones first (beyond half the worst): an unconverged first solve leaves good points a
        # few px off too, and they come back in the next round once the far clicks stop pulling
        far = seq_all.visible & (err > max(thr, 0.5 * float(np.max(np.where(seq_all.visible, err, 0.0)))))
        proposal = seq_all.visible & ~far & ((err <= thr) | keep)
        proposal[0] = seq_all.visible[0]  # frame 0 is the given state's, not the fit's
        dropped = int(seq_all.visible.sum() - proposal.sum())
        changed = dropped <= MAX_OUTLIER_SHARE * seq_all.visible.sum() and not np.array_equal(proposal, keep)
        if changed and proposal[1:].any():
            keep = proposal
        elif not moved_w:
            break
    # Annotations better than the σ floor the weights were scaled with: noise-free data, where the
    # floored weights bias forces that change fast, worst at the clip's last frames, which only one
    # frame's keypoints pin (measured, 24 clean demo clips: median net force 2.3 %, up to 16 %). From the
    # floored fit (its basin) both prior weights are cut step by step, each solve from the last kept.
    value = objective.evaluate(res.x, jacobian=False)  # the fit as it stands, for the steps below
    clean = _clean_continuation(cfg, scales.noise, _residual_rms(
        problem.reprojection().project(value.trajectory.states), _mask(seq_all, keep)))
    if clean:
        cost_now = dict(value.term_costs()).get("reprojection", np.inf)
        for _ in range(int(cfg.clean_steps)):
            it, solved = solve(_mask(seq_all, keep), value.params.forces,
                               w_smooth=w_smooth * CLEAN_STEP, w_magnitude=rcfg.w_magnitude * CLEAN_STEP,
                               w_cone=0.0, tol=min(cfg.tol, CLEAN_TOL), max_iter=max(cfg.max_iter, CLEAN_MAX_ITER))
            iterations += it
            cost = np.inf if solved is None else dict(solved[3].term_costs()).get("reprojection", np.inf)
            if not cost < cost_now:
                break
            (res, objective, problem, value), w_smooth, cost_now = solved, w_smooth * CLEAN_STEP, cost
            rcfg = dataclasses.replace(rcfg, w_magnitude=rcfg.w_magnitude * CLEAN_STEP)  # the cone stage's too
    # The rounds solve without the cone penalty: its kinks stall least_squares (measured on a clean
    # clip: 9 px residual at the evaluation cap with it, exact without it). A split outside the cones
    # is then pushed in by a continuation in the penalty weight (w_cone/1000 … w_cone), each step from
    # the last kept; a step whose keypoint cost exceeds the penalty-free one by more than CONE_FIT_SLACK
    # is not kept (if none is, the verdict reports the violation) — measured: one jump to the full
    # weight from an exact fit diverged to 49 px.
    seq = _mask(seq_all, keep)
    free_net = value.params.forces.sum(1)
    n_obs = 2 * int(seq.visible[1:].sum())
    fit_free = dict(value.term_costs()).get("reprojection", 0.0)  # the penalty-free fit, px²
    # σ floored low, not at 0.5 px: on clean data 0.5 px of keypoint error is already a 14 % net-force
    # error (measured), so there the cone may cost almost nothing
    # where the continuation ran, σ̂ is not the annotations' noise (the fit explains them better), and the
    # cone may cost only what the fit left: the residual (measured: a clean hammer clip whose σ̂ from its
    # keypoint tracks is 0.25 px went from 3.3 % to 47 % in net force within a σ̂ budget)
    sigma_budget = min(sigma, _residual_rms(problem.reprojection().project(value.trajectory.states), seq)) if clean \
        else sigma
    budget = CONE_FIT_SLACK * fit_free + 0.5 * n_obs * max(sigma_budget, CONE_SIGMA_MIN_PX) ** 2
    def fits(v) -> bool:  # v: ObjectiveValue; within the keypoint budget
        # ... and, after the clean-data continuation, keeping the net force: its weak priors no longer
        # hold what sparse frames (< 3 points) leave unobserved, and the cone penalty moved it freely
        # there (measured, clean paper clips, world frame: 0.06 % → 27 %, 0.12 % → 35 % within the budget)
        return (dict(v.term_costs()).get("reprojection", np.inf) <= budget
                and not (clean and net_force_shift(v.params.forces, free_net) > CLEAN_CONE_SHIFT))

    def inside(v) -> bool:  # every finger within CONE_TARGET_MG·m|g| of its cone
        return not (cone_violation(v.params.forces, normals_obj, v.trajectory.states[:-1, 3:7], cfg.mu)
                    > CONE_TARGET_MG * scales.force_N)

    def explains(v) -> bool:
        # the verdict's own bound on the residual RMS per coordinate, from the residuals themselves (the
        # Cauchy cost hides large ones)
        rms = _residual_rms(problem.reprojection().project(v.trajectory.states), seq)
        return not residual_above_bound(rms, sigma)

    anchor = None  # the cone stage's minimum-norm target (None: force_reference, as elsewhere)
    # Only for a fit that explains its annotations: the re-split carries the fitted wrench, and a wrong
    # wrench held inside the cones is a large, wrong squeeze (measured: a clean clip stuck at 25 px got a
    # finger force 11× the true largest, a 3 px one at 24 px 13×).
    if cfg.w_cone > 0 and not inside(value) and explains(value):
        # First the split nearest to the fit's inside the cones with the same frame-start wrench (an
        # SOCP). Body-frame forces turn with the object, so that wrench is all the motion depends on and
        # the trajectory stays as it is; world-frame forces are held while the lever arms turn, so the
        # squeeze adds a small torque and the same keypoint budget decides. Measured on the 24 clean
        # body-frame stand-in clips: the continuation alone left 7 of them 1.6–31 N outside (its kinks
        # stall least_squares at its cap) — results/README.md, "splits inside the cones".
        resplit = _split_into_cones(value.params.forces, value.trajectory.states, value.params.contacts,
                                    normals_obj, cfg.mu)
        x = None if resplit is None else objective.layout.x_from(resplit, value.params.velocity0)
        moved = None if x is None else objective.evaluate(x, jacobian=False)
        if cfg.cone_anchor and force_reference is None:
            # The cone stage's minimum-norm prior pulls towards the re-split, not towards zero: inside the
            # cones the fingers hold the load by friction, which takes normal force in proportion, so a
            # pull on the squeeze is a pull on the net force, which sparse noisy keypoints resist weakly
            # (measured: a 5 px skillet clip, 2–4 points a frame, world frame: the net force shrunk by
            # 5 %, 7.3 % off towards zero, 1.3 % towards the re-split; without the cone stage 2.1 %, with
            # the cones violated by 31 N). Even where the re-split is over the keypoint budget: it carries
            # the wrench the penalty-free rounds fitted.
            anchor = resplit
        if moved is not None and _finite(moved) and fits(moved):
            res, value = dataclasses.replace(res, x=x, cost=float(sum(moved.term_costs().values()))), moved
            # Then one solve with the full penalty from there (inside the cones its kinks are inactive):
            # the penalty-free rounds can stop in a poorer minimum with the squeeze adrift along its flat
            # null space, and the continuation's solves used to be what got them out (measured: a 5 px
            # body-frame clip at 9.4 px mean keypoint error after the rounds, 6.6 px after a cone solve).
            # Kept when it stays inside the cones and within the budget.
            it, solved = solve(seq, value.params.forces, reference=anchor, w_smooth=problem.w_smooth,
                               w_cone=cfg.w_cone, tol=max(cfg.tol, CONE_STEP_TOL))
            iterations += it
            if solved is not None and fits(solved[3]) and inside(solved[3]):
                res, objective, problem, value = solved
            res = dataclasses.replace(res, message=f"{res.message}; split moved into the friction cones")
    for w_cone in (cfg.w_cone * f for f in CONE_STEPS) if cfg.w_cone > 0 else ():
        if inside(value):
            break
        # a looser tolerance: these steps move the split inside the grasp map's null space, where the
        # penalty's kinks make least_squares crawl at 1e-8 (measured: the evaluation cap on a fit it
        # had already put 1e-7 N inside the cones)
        it, solved = solve(seq, value.params.forces, reference=anchor, w_smooth=problem.w_smooth,
                           w_cone=w_cone, tol=max(cfg.tol, CONE_STEP_TOL))
        iterations += it
        if solved is None or not fits(solved[3]):
            continue  # the next, stiffer weight from the last step kept (it may find a better way in)
        res, objective, problem, value = solved
    return res, objective, problem, keep, evidence, iterations, free_net


def _clean_continuation(cfg: FitConfig, noise: NoiseEstimate, residual_rms_px: float) -> bool:
    """Whether the refinement's clean-data continuation runs (``FitConfig.clean_steps``): σ̂ is below the
    prior weights' floor (``SIGMA_PRIOR_MIN_PX``) and either at its own floor (the per-frame poses fit
    exactly) or above twice the fit's residual RMS — the annotations are explained better than their
    estimated noise allows, so σ̂ measured something else (the track estimate's motion curvature on a
    clip of 3-point frames: 0.25 px on a clean clip whose fit leaves 0.05 px). Real noise of a few tenths
    of a pixel leaves a residual near σ̂ and keeps the floored weights. Only for the data-driven weights:
    explicit ones (``w_smooth``, ``w_magnitude``) and ``lambda_rule="fixed"`` are kept as given."""
    if not cfg.clean_steps or not noise.sigma_px < SIGMA_PRIOR_MIN_PX:
        return False
    if cfg.w_smooth is not None or cfg.w_magnitude is not None or LambdaRule(cfg.lambda_rule) is LambdaRule.FIXED:
        return False
    return bool(noise.at_floor or residual_rms_px < LOW_RESIDUAL * noise.sigma_px)


def _residual_rms(sim_px: np.ndarray, seq: Sequence) -> float:
    """px: RMS per coordinate of simulated (T, N, 2) minus annotated keypoints over the visible ones of
    frames 1..T−1 (frame 0 is the given state's); NaN when none is visible."""
    resid = (sim_px - seq.keypoints_px)[1:][seq.visible[1:]]  # (n, 2)
    return float(np.sqrt(np.mean(resid ** 2))) if resid.size else float("nan")


def _split_into_cones(forces: np.ndarray, states: np.ndarray, contacts: np.ndarray, normals_obj: np.ndarray,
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


def _with_free_velocity(objective: Objective, x: np.ndarray, model) -> tuple[Objective, np.ndarray]:
    """The objective and x with the initial velocity as a variable (if it is not one already).

    The covariance of the net wrench is taken with v0 free — a nuisance parameter marginalised under
    the same priors — because the v0 the fit holds fixed is itself an estimate (finite differences of
    noisy poses) whose error the forces absorb: left out, it is the dominant error the covariance does
    not see (measured: the true net force inside its 95 % region in 67 % of frames at 3 px)."""
    lay = objective.layout
    if lay.fit_velocity:
        return objective, x
    free = VariableLayout(lay.force_param, lay.contacts0, lay.contact_tangents, lay.velocity0, True)
    return (Objective(model, objective.state0, free, list(objective.terms), eager_jacobian=model.name == "casadi"),
            np.concatenate([x, lay.velocity0]))


def _single_threaded_blas():
    """A context limiting BLAS/LAPACK to one thread (threadpoolctl, when installed).

    The fit's linear algebra is many small dense SVDs (a few hundred columns): OpenBLAS's thread pool
    only adds overhead there, and on a loaded 2-core machine it made a fit ~6× slower (measured:
    68 s vs 11.6 s wall). Batch workers run one fit each, so one thread per fit is right there too.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: without it the fit is correct, only slower on busy machines
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def fit_sequence(seq: Sequence, cfg: FitConfig | None = None, force_reference: np.ndarray | None = None,
                 force_frame: str | None = None) -> FitResult:
    """Fit the forces of one sequence (module docstring). Pure: same input, same output.

    ``force_reference``: (T−1, K, 3) world-frame N, an optional split the minimum-norm prior pulls
    towards instead of zero (a previous pseudo-label, a grasp model's prediction; the fit benchmark's
    *oracle* row uses the true forces to show what the split alone costs the net torque).
    ``force_frame``: the simulator's :attr:`SimConfig.force_frame` — must be the one the motion was
    made with ("world", or "body": each frame's forces held in the body frame); None: the sequence's
    own (``seq.force_frame``, from its dataset's config), so a fit always agrees with its generator.

    Raises:
        ForceoptError: nothing to fit (no keypoint visible after the first frame), bad config.
    A solver failure is *not* raised: it is the result's ``status == "failed"``.
    """
    cfg, force_frame = cfg or FitConfig(), force_frame or seq.force_frame
    with _single_threaded_blas():
        result = _fit_sequence(seq, cfg, force_reference, force_frame)
        return _rescue(seq, cfg, force_reference, force_frame, result)


def _rescue(seq: Sequence, cfg: FitConfig, force_reference, force_frame: str, result: FitResult) -> FitResult:
    """A fit that does not explain its annotations, refitted without those their tracks reject.

    The per-frame test cannot judge a click in a frame with 3–4 points, and a few such outliers pull the
    whole single-shooting fit into a wrong basin (measured: a clean hammer clip with 4 outliers among 38
    annotations ended at 19 px with a finger force 10× the true largest; without them, 0.02 px). The
    track test (:func:`forceopt.fit.scales.track_outliers`) also takes a few good points, so it only
    runs here; the refit is kept when its residual RMS is lower. Its result counts them as outliers."""
    explained = not residual_above_bound(result.residual_rms_px, result.noise.sigma_px)
    if not cfg.rescue or result.status == FAILED or explained:
        return result
    # judged on all annotations, not on those the first fit kept: a fit pulled off by outliers sets
    # good points aside and keeps bad ones (measured on that hammer clip: 2 of its 3 were good)
    rejected = track_outliers(seq.keypoints_px, seq.visible, result.noise.sigma_px)
    if not rejected.any():
        return result
    try:
        refit = _fit_sequence(seq, cfg, force_reference, force_frame, set_aside=rejected)
    except ForceoptError:  # nothing left to fit after frame 0 once the refit sets those and the per-frame
        return result  # outliers aside (_check_sequence)
    if refit.status == FAILED or not refit.residual_rms_px < result.residual_rms_px:
        return result
    note = (f"refitted without {int(rejected.sum())} annotation(s) their keypoint tracks reject (the first fit "
            f"left a residual of {result.residual_rms_px:.3g} px)")
    return dataclasses.replace(refit, message=f"{refit.message} ({note})", timings=dataclasses.replace(
        refit.timings, total=refit.timings.total + result.timings.total))


def _fit_sequence(seq: Sequence, cfg: FitConfig, force_reference: np.ndarray | None,
                  force_frame: str = "world", set_aside: np.ndarray | None = None) -> FitResult:
    """One fit (fit_sequence's stages); ``set_aside``: (T, N) bool annotations counted as outliers from
    the start (the refinement may still restore those the fit passes close to)."""
    t_start = time.perf_counter()
    _check_sequence(seq)
    if force_reference is not None:
        force_reference = np.asarray(force_reference, float)
        expected = (seq.n_frames - 1, seq.contacts.shape[0], 3)
        if force_reference.shape != expected or not np.isfinite(force_reference).all():
            raise ForceoptError(f"force_reference: expected a finite array of shape {expected}, "
                                f"got shape {force_reference.shape}")
    config = SimConfig(fps=int(seq.fps), gravity=tuple(float(g) for g in seq.gravity), force_frame=force_frame)
    model = make_frame_model(cfg, seq.object, config)
    normals_obj = closest_surface_points(seq.object, seq.contacts).normals
    velocity0 = seq.state0[7:13].copy()

    init = initialise(seq, normals_obj, cfg.mu, config)
    noise = (NoiseEstimate(float(cfg.noise_px), False, 0) if cfg.noise_px is not None else
             estimate_noise_px(seq.keypoints_px, seq.visible, init.poses, init.pose_solved,
                               seq.object.keypoints, seq.camera))
    if set_aside is not None:
        noise = dataclasses.replace(noise, outliers=seq.visible & (
            set_aside if noise.outliers is None else noise.outliers | set_aside))
    n_annotated = int(seq.visible.sum())
    seq_all = seq
    if noise.n_outliers:  # clicks far off their frame's own pose: set aside (forceopt.fit.scales)
        keep = seq.visible & ~noise.outliers
        seq = dataclasses.replace(seq, visible=keep, keypoints_px=np.where(keep[..., None], seq.keypoints_px, np.nan))
        _check_sequence(seq)
    weight_N = float(seq.object.mass * np.linalg.norm(seq.gravity))
    scales = ProblemScales(noise, weight_N)
    # With the refinement on, the cone penalty waits for its last step (see _refine): the net wrench is
    # fitted first, without the penalty's kinks. A contact solve keeps it: with the contacts free, the
    # cones are what keeps the split physical, and without them it can end in a wrong basin
    # (results/fit_entry_points.md)
    problem = _Problem(seq, dataclasses.replace(cfg, w_cone=0.0) if _refines(cfg) and not cfg.fit_contacts
                       else cfg, model, force_reference, scales)
    reproj = problem.reprojection()

    def kp_of(forces, v0=velocity0):
        if not np.isfinite(forces).all():
            return None, float("inf")
        states = simulate(model, seq.state0, PhysicalParams(forces, seq.contacts, v0)).states
        if not np.isfinite(states).all():
            return states, float("inf")
        return states, kp_error_px(reproj.project(states), seq.keypoints_px, seq.visible)

    init_states, kp_init = kp_of(init.forces)
    init_forces = init.forces
    static_states, kp_static = kp_of(init.static_forces)
    if kp_static < kp_init:  # noisy poses: the implied wrench does worse than holding still
        init_forces, init_states, kp_init = init.static_forces, static_states, kp_static
    kp_init = kp_init if np.isfinite(kp_init) else float("nan")
    t_init = time.perf_counter()
    notes: list[str] = []

    forces, warm_evals, iterations = init_forces, 0, 0
    if cfg.fit_velocity:
        # v0 first, without cones: forces alone can absorb a wrong v0 (an alternating correction
        # frame after frame), which only the priors tell apart; Gauss-Newton resolves that exactly
        # here, while cone penalties/constraints (kinks) make it crawl.
        forces, warm_evals = _warm_start(problem, forces, seq.contacts, normals_obj, velocity0, penalty=False)
        res0, objective, iterations = _solve(problem, forces, seq.contacts, normals_obj, velocity0,
                                             constrained=False)
        if res0.status != FAILED:
            value = objective.evaluate(res0.x, jacobian=False)
            if np.isfinite(kp_of(value.params.forces, value.params.velocity0)[1]):
                forces, velocity0 = value.params.forces, value.params.velocity0
    if cfg.warm_start:
        warm, evals = _warm_start(problem, forces, seq.contacts, normals_obj, velocity0, penalty=WARM_PENALTY)
        warm_evals += evals
        if np.isfinite(kp_of(warm, velocity0)[1]):
            forces = warm
        else:  # a diverged warm start: the full solve starts from the finite start instead
            notes.append("warm start diverged; the full solve started from the initialisation")
    t_warm = time.perf_counter()

    start_forces = forces
    res, objective, it = _solve(problem, forces, seq.contacts, normals_obj, velocity0)
    iterations += it
    value = objective.evaluate(res.x, jacobian=False)
    finite_end = _finite(value)
    if (res.status == FAILED or not finite_end) and not np.array_equal(start_forces, init_forces):
        # a diverged stage: solve again from the initialisation (finite by construction)
        notes.append(f"the solve from the warm start failed ({res.message}); solved again from the initialisation")
        res, objective, it = _solve(problem, init_forces, seq.contacts, normals_obj, velocity0)
        iterations += it
        value = objective.evaluate(res.x, jacobian=False)
    evidence, free_net = None, None
    refine_at = None  # what _refine starts from
    if _refines(cfg) and res.status != FAILED and _finite(value):
        refine_at = (seq_all, cfg, normals_obj, res, objective, problem)
        if cfg.fit_contacts:
            refine_at, it = _fixed_contacts(seq, seq_all, cfg, model, force_reference, scales, velocity0, value)
            iterations += it
    if refine_at is not None:
        keep = seq.visible.copy()
        r_seq, r_cfg, r_normals, res, objective, problem = refine_at
        res, objective, problem, keep, evidence, it, free_net = _refine(
            r_seq, keep, r_cfg, model, force_reference, scales, r_normals, velocity0, res, objective, problem)
        iterations += it
        seq = _mask(seq_all, keep)
        reproj = problem.reprojection()
        value = objective.evaluate(res.x, jacobian=False)
        outliers = seq_all.visible & ~keep
        noise = dataclasses.replace(noise, outliers=outliers)
        _, kp_init = kp_of(init_forces)  # on the annotations kept, as kp_final
        kp_init = kp_init if np.isfinite(kp_init) else float("nan")
    t_solve = time.perf_counter()

    params, states = value.params, value.trajectory.states
    finite = _finite(value)
    status = res.status if finite else FAILED
    message = res.message if finite else f"{res.message}; non-finite trajectory"
    sim_px = reproj.project(states) if finite else np.full(seq.keypoints_px.shape, np.nan)
    errors = np.where(seq.visible, np.linalg.norm(sim_px - seq.keypoints_px, axis=-1), np.nan)
    contacts_final = params.contacts
    normals_final = closest_surface_points(seq.object, contacts_final).normals
    kp_final = kp_error_px(sim_px, seq.keypoints_px, seq.visible) if finite else float("nan")
    cone_v = (cone_violation(params.forces, normals_final, states[:-1, 3:7], cfg.mu) if finite else float("nan"))
    residual_rms = _residual_rms(sim_px, seq) if finite else float("nan")
    uncertainty = None
    if finite:
        unc_objective, unc_x = _with_free_velocity(objective, res.x, model)
        full = unc_objective.evaluate(unc_x, jacobian=True)
        # scaled by σ̂, by the σ the evidence chose with λ, or by the residual, whichever is largest: on
        # noise-free data σ̂ sits at its floor and what the fit leaves unexplained (solver tolerance, the
        # cone) is the error's scale; on sparse noisy clips σ̂ runs low
        scales_px = (noise.sigma_px, residual_rms, np.nan if evidence is None else evidence.sigma_px)
        sigma_unc = max(s for s in scales_px if np.isfinite(s))  # σ̂ is always finite
        uncertainty = wrench_uncertainty(full.jacobian, unc_objective.layout.d_params(unc_x), seq.n_frames - 1,
                                         contacts_final, states[:-1, 3:7], sigma_unc)
    verdict = judge(solver_failed=status == FAILED, message=message, finite=finite, kp_error_px=kp_final,
                    kp_error_init_px=kp_init, residual_rms_px=residual_rms, sigma_px=noise.sigma_px,
                    sigma_at_floor=noise.at_floor, visible=seq.visible, forces=params.forces,
                    weight_N=weight_N, cone_violation_N=cone_v, n_outliers=noise.n_outliers,
                    n_annotations=n_annotated, sigma_estimated=noise.estimated,
                    cone_shift=net_force_shift(params.forces, free_net) if finite else float("nan"),
                    status=status, residual_px=sim_px - seq.keypoints_px,
                    net_force_cov=None if uncertainty is None else uncertainty.net_force_cov,
                    lambda_smooth=float("nan") if evidence is None else evidence.lambda_smooth,
                    evidence_sigma_px=float("nan") if evidence is None else evidence.sigma_px)
    if noise.n_outliers:
        notes.append(f"{noise.n_outliers} outlier annotation(s) set aside")
    if notes:
        message = f"{message} ({'; '.join(notes)})"
    gt = None
    if seq.has_ground_truth and finite:
        # Body-frame forces turn with the body: the frame-start torque is what the motion pins exactly.
        # World-frame forces: the torque the integrator applied, averaged over the frame's substep
        # rotations (from the simulator, the same physics as either model; forceopt.metrics).
        if config.force_frame == "body":
            sub, gt_sub = states[:-1, None, 3:7], seq.gt_states[:-1, None, 3:7]
        else:
            sim = make_simulator("torch")
            sub = sim.substep_states_object(seq.object, states, params.forces, contacts_final, config)[..., 3:7]
            gt_sub = sim.substep_states_object(seq.object, seq.gt_states, seq.gt_forces, seq.contacts,
                                               config)[..., 3:7]
        gt = ground_truth_metrics(params.forces, contacts_final, states, seq.gt_forces, seq.contacts, seq.gt_states,
                                  sub, gt_sub)
    t_end = time.perf_counter()
    return FitResult(
        sequence=seq.id, timestamps=tuple(seq.timestamps) or tuple(seq.frames), status=status, message=message,
        config=cfg, weights=(problem.w_mag, problem.w_smooth), forces=params.forces, contacts=contacts_final,
        velocity0=params.velocity0, states=states, keypoints_px=sim_px, observed_px=seq.keypoints_px, kp_errors_px=errors,
        init_forces=init_forces, init_states=init_states if init_states is not None else np.full_like(states, np.nan),
        kp_error_px=kp_final, kp_error_init_px=kp_init, iterations=int(iterations),
        n_evaluations=int(warm_evals + objective.n_evaluations), history=res.history,
        term_costs=tuple(value.term_costs().items()) if finite else (),
        cone_violation_N=cone_v,
        timings=Timings(t_init - t_start, t_warm - t_init, t_solve - t_warm, t_end - t_start),
        ground_truth=gt, force_reference=force_reference,
        noise=noise, weight_N=weight_N, residual_rms_px=residual_rms, robust_scale_px=problem.robust_scale_px,
        verdict=verdict, uncertainty=uncertainty, evidence=evidence, free_net_force=free_net, force_frame=force_frame,
    )


__all__ = ["CONVERGED", "fit_sequence", "make_frame_model"]
