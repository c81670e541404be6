"""Stages 2–3, warm start and full solve. Single shooting over the whole clip is strongly nonlinear in
the torque (a wrong early torque spins the object and every later frame with it), so a frame-by-frame
warm start first puts the full problem in its basin; the full solve then fits all frames at once with
the configured solver and frame model."""

from __future__ import annotations

import time

import numpy as np

from forceopt.fit.cone import ComponentForces, tangent_basis, world_normals
from forceopt.fit.config import ConeMode, Solver
from forceopt.fit.costs import MagnitudePrior
from forceopt.fit.objective import Objective
from forceopt.fit.solvers import solve_casadi, solve_scipy
from forceopt.fit.solvers.result import FAILED, SolverResult
from forceopt.fit.stages.start import simulated_kp_error
from forceopt.fit.stages.state import FitState, Problem, Solution, finite
from forceopt.fit.trajectory import simulate
from forceopt.fit.variables import PhysicalParams, VariableLayout
from forceopt.objects.surface import closest_surface_points

MAX_ROUNDS = 3  # re-linearisations of the cone normals (and contact projections) per full solve
WARM_TOL = 1e-6  # per-frame problems: a start for the full solve, not the answer
WARM_PENALTY = True  # per-frame fits keep the cone too: a free split would start the full solve far outside it
ROTATION_TOL = 1e-10  # quaternion distance below which a re-linearisation changes nothing


def warm_start(problem: Problem, forces0: np.ndarray, contacts: np.ndarray, normals_obj: np.ndarray,
               velocity0: np.ndarray, penalty: bool) -> tuple[np.ndarray, int]:
    """Frame-by-frame fit: the forces of frames t..t+w−1 (w = ``warm_window``) fitted to the keypoints
    of t+1..t+w from the simulated state at t, the first kept. Returns forces (T−1, K, 3) and the
    evaluations used."""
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


def full_solve(problem: Problem, forces: np.ndarray, contacts: np.ndarray, normals_obj: np.ndarray,
               velocity0: np.ndarray, constrained: bool = True) -> tuple[SolverResult, Objective, int]:
    """A full solve (all frames); ``constrained``: with the configured solver and its cone handling,
    else least_squares without cones. The cone moves with the object: least_squares' penalty follows
    the simulated rotations, while IPOPT's (and the pyramid's / smooth map's) normals are taken at a
    reference trajectory, re-linearised at the solution until the rotations stop changing (with
    ``fit_contacts`` also the contacts, projected onto the mesh after each round)."""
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


def solve_stage(state: FitState) -> None:
    """Warm start and full solve from the initialisation; sets ``state.solution`` (and, with
    ``fit_velocity``, ``state.velocity0``)."""
    seq, cfg, problem, model = state.seq, state.cfg, state.problem, state.model
    reproj = problem.reprojection()
    forces = state.init_forces
    if cfg.fit_velocity:
        # v0 first, without cones: forces alone can absorb a wrong v0 (an alternating correction frame
        # after frame) which only the priors tell apart; Gauss-Newton resolves that exactly here, while
        # the cone's kinks make it crawl. Off by default: v0 is not observable from the keypoints
        # (tests/fit/test_observability.py), so the initial state is taken as given, as in the paper.
        forces, state.warm_evals = warm_start(problem, forces, seq.contacts, state.normals_obj, state.velocity0,
                                              penalty=False)
        res0, objective, state.iterations = full_solve(problem, forces, seq.contacts, state.normals_obj,
                                                       state.velocity0, constrained=False)
        if res0.status != FAILED:
            value = objective.evaluate(res0.x, jacobian=False)
            if np.isfinite(simulated_kp_error(model, seq, reproj, value.params.forces, value.params.velocity0)[1]):
                forces, state.velocity0 = value.params.forces, value.params.velocity0
    if cfg.warm_start:
        warm, evals = warm_start(problem, forces, seq.contacts, state.normals_obj, state.velocity0,
                                 penalty=WARM_PENALTY)
        state.warm_evals += evals
        if np.isfinite(simulated_kp_error(model, seq, reproj, warm, state.velocity0)[1]):
            forces = warm
        else:  # a diverged warm start: the full solve starts from the finite start instead
            state.notes.append("warm start diverged; the full solve started from the initialisation")
    state.t_warm = time.perf_counter()

    start_forces = forces
    res, objective, it = full_solve(problem, forces, seq.contacts, state.normals_obj, state.velocity0)
    state.iterations += it
    value = objective.evaluate(res.x, jacobian=False)
    if (res.status == FAILED or not finite(value)) and not np.array_equal(start_forces, state.init_forces):
        # a diverged stage: solve again from the initialisation (finite by construction)
        state.notes.append(f"the solve from the warm start failed ({res.message}); solved again from the "
                           "initialisation")
        res, objective, it = full_solve(problem, state.init_forces, seq.contacts, state.normals_obj,
                                        state.velocity0)
        state.iterations += it
        value = objective.evaluate(res.x, jacobian=False)
    state.solution = Solution(res, objective, problem, value)
