"""A fit's verdict: ``ok``, ``suspect`` or ``failed``, with the reasons, from checks any user would make.

Checks (each adds a reason; thresholds are in the problem's own scales, see
:mod:`forceopt.fit.scales`):
- the solver failed or the trajectory is not finite → ``failed``;
- the final keypoint error is not below the initialisation's → ``suspect`` (nothing was gained);
- the residual RMS per coordinate is below ``LOW_RESIDUAL`` × σ̂ (the fit follows the noise — too
  few keypoints to pin the pose, or too weak a prior) or above ``HIGH_RESIDUAL`` × σ̂ (it does not
  explain the annotations) → ``suspect``; σ̂ is the sequence's estimated annotation noise, and the
  low check is skipped on noise-free data (σ̂ at its floor: there the residual *should* vanish);
- a simulated frame with fewer than 3 visible keypoints (its pose is not pinned by its own
  annotations; only the dynamics tie it to its neighbours) → ``suspect``;
- a finger force above ``MAX_FORCE_MG`` × m|g| (far beyond what holds a hand-held object) → ``suspect``;
- a friction-cone violation above ``CONE_TOL_MG`` × m|g| → ``suspect``;
- more than ``MAX_OUTLIER_FRACTION`` of the annotations set aside as outliers → ``suspect``;
- the annotation noise could not be estimated (no redundancy in the clip) and was assumed → ``suspect``;
- the cone stage moved the net force by more than ``CONE_SHIFT_MAX`` (relative, all frames) from the
  penalty-free fit's → ``suspect``: ill-conditioned. The stage should move the split, not the net force;
  where it moves the net force, the friction cones and the keypoints pull against each other along a
  nearly flat valley, its solves crawl (evaluation caps, spurious tolerance stops), and where they stop
  is decided by rounding. Measured on 264 benchmark clips fitted with two BLAS kernels: the two clips
  more than 0.6 % apart in net force (1 % and 11 %) both carry this flag under either kernel, no clip
  without it is more than 0.54 % apart, and the flagged clips' median net-force error is 8 % against
  2.6 % for the others on paper-length clips (21 % vs 5.6 % on short ones) — results/README.md, "BLAS
  kernels and threads".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OK, SUSPECT, FAILED = "ok", "suspect", "failed"
LOW_RESIDUAL = 0.5
HIGH_RESIDUAL = 3.0
MAX_FORCE_MG = 20.0
CONE_TOL_MG = 5e-2  # a penalty leaves small violations (measured ~2 % of m|g| at 2 px noise); these are not a trust problem
MIN_VISIBLE = 3
MAX_OUTLIER_FRACTION = 0.1  # more outliers than this: the annotations themselves are doubtful
CONE_SHIFT_MAX = 0.05  # ~1.5× the median net-force error at 5 px on the paper benchmark


def residual_above_bound(residual_rms_px: float, sigma_px: float) -> bool:
    """The fit does not explain its annotations: residual RMS per coordinate above HIGH_RESIDUAL ×
    max(σ̂, 1 px) (px; a NaN residual is not above). The verdict's check, which the fit's cone stage and
    its rescue also use."""
    return bool(residual_rms_px > HIGH_RESIDUAL * max(sigma_px, 1.0))


@dataclass(frozen=True)
class Verdict:
    """label: "ok" | "suspect" | "failed"; reasons: one short sentence per failed check."""

    label: str
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"verdict": self.label, "reasons": list(self.reasons)}


def judge(*, solver_failed: bool, message: str, finite: bool, kp_error_px: float, kp_error_init_px: float,
          residual_rms_px: float, sigma_px: float, sigma_at_floor: bool, visible: np.ndarray,
          forces: np.ndarray, weight_N: float, cone_violation_N: float, n_outliers: int = 0,
          n_annotations: int = 0, sigma_estimated: bool = True, cone_shift: float = float("nan")) -> Verdict:
    """The verdict of the module docstring.

    Args:
        residual_rms_px: RMS of the per-coordinate keypoint residuals over visible points of frames 1..T−1.
        sigma_px: estimated annotation noise σ̂ (px per coordinate); sigma_at_floor: σ̂ is the floor;
        sigma_estimated: False when σ̂ was assumed because the clip carries no redundancy to measure it.
        visible: (T, N) bool; forces: (T−1, K, 3) N; weight_N: m|g|.
        cone_shift: how far the cone stage moved the net force, relative (NaN: it did not run;
            :attr:`forceopt.fit.result.FitResult.cone_shift`).
    """
    if solver_failed or not finite:
        return Verdict(FAILED, (f"solver failed: {message}" if solver_failed else "non-finite trajectory",))
    reasons = []
    if np.isfinite(kp_error_init_px) and not kp_error_px < kp_error_init_px:
        reasons.append(f"keypoint error {kp_error_px:.3g} px is not below the initialisation's "
                       f"{kp_error_init_px:.3g} px")
    if not sigma_estimated:
        reasons.append(f"annotation noise not measurable (no frame with 4 keypoints, no track of 4 frames): "
                       f"assumed {sigma_px:.3g} px (set it with --noise-px)")
    elif not sigma_at_floor and residual_rms_px < LOW_RESIDUAL * sigma_px:
        reasons.append(f"residual {residual_rms_px:.3g} px is below {LOW_RESIDUAL:g}× the estimated noise "
                       f"{sigma_px:.3g} px (fitting the noise)")
    if residual_above_bound(residual_rms_px, sigma_px):
        reasons.append(f"residual {residual_rms_px:.3g} px is above {HIGH_RESIDUAL:g}× the estimated noise "
                       f"{sigma_px:.3g} px")
    few = np.flatnonzero(visible[1:].sum(axis=1) < MIN_VISIBLE) + 1
    if few.size:
        reasons.append(f"{few.size} frame(s) with fewer than {MIN_VISIBLE} visible keypoints "
                       f"(first: frame {int(few[0])})")
    fmax = float(np.linalg.norm(forces, axis=-1).max()) if forces.size else 0.0
    if fmax > MAX_FORCE_MG * weight_N:
        reasons.append(f"finger force {fmax:.3g} N is above {MAX_FORCE_MG:g}× the object's weight "
                       f"({weight_N:.3g} N)")
    if n_annotations and n_outliers > MAX_OUTLIER_FRACTION * n_annotations:
        reasons.append(f"{n_outliers} of {n_annotations} annotations set aside as outliers")
    if cone_violation_N > CONE_TOL_MG * weight_N:
        reasons.append(f"friction-cone violation {cone_violation_N:.3g} N")
    if cone_shift > CONE_SHIFT_MAX:
        reasons.append(f"ill-conditioned: the friction cones moved the net force by {100 * cone_shift:.3g} % "
                       f"(the cones and the keypoints disagree, and rounding decides where the fit stops)")
    return Verdict(SUSPECT if reasons else OK, tuple(reasons))
