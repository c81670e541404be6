"""``fit_sequence``: one sequence's forces (and optionally contacts, initial velocity) by trajectory
optimisation through the simulator, as the stages of :mod:`forceopt.fit.stages` in order.

Only the net wrench is observable (DESIGN.md §7); which prior split it between the fingers is
recorded in the result (``config.prior``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.fit.config import FitConfig
from forceopt.fit.result import FitResult
from forceopt.fit.solvers.result import CONVERGED
from forceopt.fit.stages.assemble import assemble
from forceopt.fit.stages.cones import cone_stage
from forceopt.fit.stages.refine import clean_continuation, refine_rounds, refinement_start
from forceopt.fit.stages.rescue import rescue
from forceopt.fit.stages.solve import solve_stage
from forceopt.fit.stages.start import initial_state, make_frame_model, simulated_kp_error
from forceopt.fit.stages.state import Solution, mask


def _fit_sequence(seq: Sequence, cfg: FitConfig, force_reference: np.ndarray | None,
                  force_frame: str = "world", set_aside: np.ndarray | None = None) -> FitResult:
    """One fit (fit_sequence's stages, without the rescue); ``set_aside``: (T, N) bool annotations
    counted as outliers from the start (the refinement may still restore those the fit passes close to)."""
    state = initial_state(seq, cfg, force_reference, force_frame, set_aside)
    solve_stage(state)
    r = refinement_start(state)
    if r is not None:
        refine_rounds(r)
        clean_continuation(r)
        cone_stage(r)
        state.iterations += r.iterations
        state.evidence, state.free_net = r.evidence, r.free_net
        state.seq = mask(state.seq_all, r.keep)
        sol = r.solution
        state.solution = Solution(sol.res, sol.objective, sol.problem,
                                  sol.objective.evaluate(sol.res.x, jacobian=False))
        state.problem = sol.problem
        state.noise = dataclasses.replace(state.noise, outliers=state.seq_all.visible & ~r.keep)
        _, kp_init = simulated_kp_error(state.model, state.seq, sol.problem.reprojection(), state.init_forces,
                                        state.seq.state0[7:13].copy())  # on the annotations kept, as kp_final
        state.kp_init = kp_init if np.isfinite(kp_init) else float("nan")
    state.t_solve = time.perf_counter()
    return assemble(state)


def _single_threaded_blas():
    """A context limiting BLAS/LAPACK to one thread (threadpoolctl, when installed): the fit's linear
    algebra is many small dense SVDs, where OpenBLAS's thread pool only adds overhead, most on a loaded
    machine; batch workers run one fit each, so one thread per fit is right there too."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: without it the fit is correct, only slower on busy machines
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def fit_sequence(seq: Sequence, cfg: FitConfig | None = None, force_reference: np.ndarray | None = None,
                 force_frame: str | None = None) -> FitResult:
    """Fit the forces of one sequence (:mod:`forceopt.fit.stages`). Pure: same input, same output.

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
        # _fit_sequence looked up at call time, so that a test may wrap it
        return rescue(seq, cfg, result, lambda set_aside: _fit_sequence(
            seq, cfg, force_reference, force_frame, set_aside=set_aside))


__all__ = ["CONVERGED", "fit_sequence", "make_frame_model"]
