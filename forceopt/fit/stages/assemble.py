"""Stage 6, the result: the fit's keypoints, errors and cone violation, the net wrench's uncertainty,
the verdict and, where the sequence has them, the ground-truth metrics, as one :class:`FitResult`."""

from __future__ import annotations

import time

import numpy as np

from forceopt.fit.objective import Objective
from forceopt.fit.result import FitResult, Timings, net_force_shift
from forceopt.fit.solvers.result import FAILED
from forceopt.fit.stages.state import FitState, finite, residual_rms
from forceopt.fit.uncertainty import wrench_uncertainty
from forceopt.fit.variables import VariableLayout
from forceopt.fit.verdict import judge
from forceopt.metrics import cone_violation, ground_truth_metrics, kp_error_px
from forceopt.objects.surface import closest_surface_points
from forceopt.sim import make_simulator


def with_free_velocity(objective: Objective, x: np.ndarray, model) -> tuple[Objective, np.ndarray]:
    """The objective and x with the initial velocity as a variable (if it is not one already).

    The covariance of the net wrench is taken with v0 free, a nuisance parameter marginalised under the
    same priors, because the v0 the fit holds fixed is itself an estimate (finite differences of noisy
    poses) whose error the forces absorb: left out, it is the dominant error the covariance misses."""
    lay = objective.layout
    if lay.fit_velocity:
        return objective, x
    free = VariableLayout(lay.force_param, lay.contacts0, lay.contact_tangents, lay.velocity0, True)
    return (Objective(model, objective.state0, free, list(objective.terms), eager_jacobian=model.name == "casadi"),
            np.concatenate([x, lay.velocity0]))


def _uncertainty(state: FitState, rms: float):
    """The net wrench's uncertainty at the solution, v0 free (:func:`with_free_velocity`)."""
    res, objective, value = state.solution.res, state.solution.objective, state.solution.value
    noise, evidence, states = state.noise, state.evidence, value.trajectory.states
    unc_objective, unc_x = with_free_velocity(objective, res.x, state.model)
    full = unc_objective.evaluate(unc_x, jacobian=True)
    # scaled by σ̂, by the σ the evidence chose with λ, or by the residual, whichever is largest: on
    # noise-free data σ̂ sits at its floor and what the fit leaves unexplained (solver tolerance, the
    # cone) is the error's scale; on sparse noisy clips σ̂ runs low
    scales_px = (noise.sigma_px, rms, np.nan if evidence is None else evidence.sigma_px)
    sigma_unc = max(s for s in scales_px if np.isfinite(s))  # σ̂ is always finite
    return wrench_uncertainty(full.jacobian, unc_objective.layout.d_params(unc_x), state.seq.n_frames - 1,
                              value.params.contacts, states[:-1, 3:7], sigma_unc)


def _ground_truth(state: FitState, value):
    """The fit against the sequence's ground truth (:func:`forceopt.metrics.ground_truth_metrics`).

    Body-frame forces turn with the body: the frame-start torque is what the motion pins exactly.
    World-frame forces: the torque the integrator applied, averaged over the frame's substep rotations
    (from the simulator, the same physics as either model)."""
    seq, config, params, states = state.seq, state.config, value.params, value.trajectory.states
    if config.force_frame == "body":
        sub, gt_sub = states[:-1, None, 3:7], seq.gt_states[:-1, None, 3:7]
    else:
        sim = make_simulator("torch")
        sub = sim.substep_states_object(seq.object, states, params.forces, params.contacts, config)[..., 3:7]
        gt_sub = sim.substep_states_object(seq.object, seq.gt_states, seq.gt_forces, seq.contacts, config)[..., 3:7]
    return ground_truth_metrics(params.forces, params.contacts, states, seq.gt_forces, seq.contacts, seq.gt_states,
                                sub, gt_sub)


def assemble(state: FitState) -> FitResult:
    """The :class:`FitResult` of ``state.solution`` (its ``value`` the objective at its ``res.x``)."""
    seq, cfg, noise = state.seq, state.cfg, state.noise
    res, objective, problem, value = (state.solution.res, state.solution.objective, state.solution.problem,
                                      state.solution.value)
    evidence, notes = state.evidence, state.notes
    reproj = problem.reprojection()
    params, states = value.params, value.trajectory.states
    ok = finite(value)
    status = res.status if ok else FAILED
    message = res.message if ok else f"{res.message}; non-finite trajectory"
    sim_px = reproj.project(states) if ok else np.full(seq.keypoints_px.shape, np.nan)
    errors = np.where(seq.visible, np.linalg.norm(sim_px - seq.keypoints_px, axis=-1), np.nan)
    contacts_final = params.contacts
    normals_final = closest_surface_points(seq.object, contacts_final).normals
    kp_final = kp_error_px(sim_px, seq.keypoints_px, seq.visible) if ok else float("nan")
    cone_v = (cone_violation(params.forces, normals_final, states[:-1, 3:7], cfg.mu) if ok else float("nan"))
    rms = residual_rms(sim_px, seq) if ok else float("nan")
    uncertainty = _uncertainty(state, rms) if ok else None
    verdict = judge(solver_failed=status == FAILED, message=message, finite=ok, kp_error_px=kp_final,
                    kp_error_init_px=state.kp_init, residual_rms_px=rms, sigma_px=noise.sigma_px,
                    sigma_at_floor=noise.at_floor, visible=seq.visible, forces=params.forces,
                    weight_N=state.weight_N, cone_violation_N=cone_v, n_outliers=noise.n_outliers,
                    n_annotations=state.n_annotated, sigma_estimated=noise.estimated,
                    cone_shift=net_force_shift(params.forces, state.free_net) if ok else float("nan"),
                    status=status, residual_px=sim_px - seq.keypoints_px,
                    net_force_cov=None if uncertainty is None else uncertainty.net_force_cov,
                    lambda_smooth=float("nan") if evidence is None else evidence.lambda_smooth,
                    evidence_sigma_px=float("nan") if evidence is None else evidence.sigma_px)
    if noise.n_outliers:
        notes.append(f"{noise.n_outliers} outlier annotation(s) set aside")
    if notes:
        message = f"{message} ({'; '.join(notes)})"
    gt = _ground_truth(state, value) if seq.has_ground_truth and ok else None
    t_end = time.perf_counter()
    init_states = state.init_states
    return FitResult(
        sequence=seq.id, timestamps=tuple(seq.timestamps) or tuple(seq.frames), status=status, message=message,
        config=cfg, weights=(problem.w_mag, problem.w_smooth), forces=params.forces, contacts=contacts_final,
        velocity0=params.velocity0, states=states, keypoints_px=sim_px, observed_px=seq.keypoints_px, kp_errors_px=errors,
        init_forces=state.init_forces,
        init_states=init_states if init_states is not None else np.full_like(states, np.nan),
        kp_error_px=kp_final, kp_error_init_px=state.kp_init, iterations=int(state.iterations),
        n_evaluations=int(state.warm_evals + objective.n_evaluations), history=res.history,
        term_costs=tuple(value.term_costs().items()) if ok else (),
        cone_violation_N=cone_v,
        timings=Timings(state.t_init - state.t_start, state.t_warm - state.t_init, state.t_solve - state.t_warm,
                        t_end - state.t_start),
        ground_truth=gt, force_reference=state.force_reference,
        noise=noise, weight_N=state.weight_N, residual_rms_px=rms, robust_scale_px=problem.robust_scale_px,
        verdict=verdict, uncertainty=uncertainty, evidence=evidence, free_net_force=state.free_net,
        force_frame=state.force_frame,
    )
