"""Stage 1, the initial state: the frame model, the noise estimate with the per-frame outliers set
aside, the scaled problem, and the start the warm start begins from (:mod:`forceopt.fit.init`)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError
from forceopt.fit.config import FitConfig, SimModel
from forceopt.fit.costs import ReprojectionTerm
from forceopt.fit.init import initialise
from forceopt.fit.scales import NoiseEstimate, ProblemScales, estimate_noise_px
from forceopt.fit.stages.state import FitState, Problem, check_sequence, refines
from forceopt.fit.trajectory import simulate
from forceopt.fit.variables import PhysicalParams
from forceopt.metrics import kp_error_px
from forceopt.objects.surface import closest_surface_points
from forceopt.sim import SimConfig, make_simulator
from forceopt.sim.finite_diff import FDSteps


def make_frame_model(cfg: FitConfig, obj, config: SimConfig):
    """The frame model ``cfg.sim`` names, from :func:`forceopt.sim.make_simulator`: "casadi" is the
    CasADi backend's exact model, "pybullet" PyBullet with the paper's central differences."""
    if SimModel(cfg.sim) is SimModel.CASADI:
        return make_simulator("casadi").frame_model(obj, config)
    return make_simulator("pybullet").frame_model(
        obj, config, FDSteps(cfg.fd_state_step, cfg.fd_force_step, cfg.fd_contact_step))


def simulated_kp_error(model, seq: Sequence, reproj: ReprojectionTerm, forces: np.ndarray,
                       velocity0: np.ndarray) -> tuple[np.ndarray | None, float]:
    """(states or None, px): ``forces`` simulated from ``seq``'s initial state with ``velocity0``, and
    their mean keypoint error on ``seq``'s annotations (inf where the forces or states are not finite)."""
    if not np.isfinite(forces).all():
        return None, float("inf")
    states = simulate(model, seq.state0, PhysicalParams(forces, seq.contacts, velocity0)).states
    if not np.isfinite(states).all():
        return states, float("inf")
    return states, kp_error_px(reproj.project(states), seq.keypoints_px, seq.visible)


def _checked_reference(seq: Sequence, force_reference) -> np.ndarray | None:
    if force_reference is None:
        return None
    force_reference = np.asarray(force_reference, float)
    expected = (seq.n_frames - 1, seq.contacts.shape[0], 3)
    if force_reference.shape != expected or not np.isfinite(force_reference).all():
        raise ForceoptError(f"force_reference: expected a finite array of shape {expected}, "
                            f"got shape {force_reference.shape}")
    return force_reference


def initial_state(seq: Sequence, cfg: FitConfig, force_reference: np.ndarray | None, force_frame: str,
                  set_aside: np.ndarray | None) -> FitState:
    """The fit before any solve. ``set_aside``: (T, N) bool annotations counted as outliers from the
    start (the rescue's refit)."""
    t_start = time.perf_counter()
    check_sequence(seq)
    force_reference = _checked_reference(seq, force_reference)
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
        check_sequence(seq)
    weight_N = float(seq.object.mass * np.linalg.norm(seq.gravity))
    scales = ProblemScales(noise, weight_N)
    # With the refinement on, the cone penalty waits for the cone stage: the net wrench is fitted first,
    # without the penalty's kinks. A contact solve keeps it: with the contacts free, the cones are what
    # keeps the split physical (results/fit_entry_points.md)
    problem = Problem(seq, dataclasses.replace(cfg, w_cone=0.0) if refines(cfg) and not cfg.fit_contacts
                      else cfg, model, force_reference, scales)
    reproj = problem.reprojection()

    init_states, kp_init = simulated_kp_error(model, seq, reproj, init.forces, velocity0)
    init_forces = init.forces
    static_states, kp_static = simulated_kp_error(model, seq, reproj, init.static_forces, velocity0)
    if kp_static < kp_init:  # noisy poses: the implied wrench does worse than holding still
        init_forces, init_states, kp_init = init.static_forces, static_states, kp_static
    kp_init = kp_init if np.isfinite(kp_init) else float("nan")
    return FitState(
        seq_all=seq_all, seq=seq, cfg=cfg, force_reference=force_reference, force_frame=force_frame,
        config=config, model=model, normals_obj=normals_obj, velocity0=velocity0, noise=noise, scales=scales,
        n_annotated=n_annotated, weight_N=weight_N, problem=problem, init_forces=init_forces,
        init_states=init_states, kp_init=kp_init, t_start=t_start, t_init=time.perf_counter())
