"""Stage 7, the rescue (``FitConfig.rescue``): a fit that does not explain its annotations is fitted
again without the clicks their own keypoint tracks reject. The per-frame test cannot judge a click in a
frame of 3–4 points, and a few such outliers pull single shooting into a wrong basin the refinement
cannot leave. The track test also takes a few good points, so it runs only here, and the refit is
kept only when its residual RMS is lower."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError
from forceopt.fit.config import FitConfig
from forceopt.fit.result import FitResult
from forceopt.fit.scales import track_outliers
from forceopt.fit.solvers.result import FAILED
from forceopt.fit.verdict import residual_above_bound


def rescue(seq: Sequence, cfg: FitConfig, result: FitResult,
           refit: Callable[[np.ndarray], FitResult]) -> FitResult:
    """``result``, or the refit ``refit(set_aside)`` (a fit of ``seq`` with those (T, N) annotations
    set aside) when it explains them better. The refit's result counts them as outliers."""
    explained = not residual_above_bound(result.residual_rms_px, result.noise.sigma_px)
    if not cfg.rescue or result.status == FAILED or explained:
        return result
    # judged on all annotations, not on those the first fit kept: a fit pulled off by outliers sets
    # good points aside and keeps bad ones
    rejected = track_outliers(seq.keypoints_px, seq.visible, result.noise.sigma_px)
    if not rejected.any():
        return result
    try:
        refitted = refit(rejected)
    except ForceoptError:  # nothing left to fit after frame 0 once the refit sets those and the per-frame
        return result  # outliers aside (stages.state.check_sequence)
    if refitted.status == FAILED or not refitted.residual_rms_px < result.residual_rms_px:
        return result
    note = (f"refitted without {int(rejected.sum())} annotation(s) their keypoint tracks reject (the first fit "
            f"left a residual of {result.residual_rms_px:.3g} px)")
    return dataclasses.replace(refitted, message=f"{refitted.message} ({note})", timings=dataclasses.replace(
        refitted.timings, total=refitted.timings.total + result.timings.total))
