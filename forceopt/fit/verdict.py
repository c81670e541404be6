"""A fit's verdict: ``ok``, ``suspect`` or ``failed``, with reasons, notes and the diagnostics it rests on.

``suspect`` means "expect a larger net-force error than the fits called ``ok``": its checks are those that
predict a large error on the noisy benchmark rows, and its one data-derived threshold is taken from there
(results/fit_verdict.md). Thresholds are in the problem's own scales (:mod:`forceopt.fit.scales`).

Reasons (each makes the fit ``suspect``):
- the solver failed or the trajectory is not finite → ``failed``;
- the evidence chose a smoothness λ below ``LAMBDA_SMOOTH_MIN`` on noisy annotations: the data ask for
  forces that change within the clip, and what such a force does between frames is pinned by second
  differences of noisy poses. The benchmark's predictor of a large error;
- the cone stage moved the net force by more than ``CONE_SHIFT_MAX`` (relative, all frames) from the
  penalty-free fit's: ill-conditioned. The stage should move the split, not the net force; where it
  moves the net force, the friction cones and the keypoints pull against each other along a nearly flat
  valley, its solves crawl, and rounding decides where they stop (results/README.md, "BLAS kernels and
  threads");
- checks that the fit did its job, too rare on the benchmark to measure, kept for the failures they
  catch (a wrong basin, a runaway finger): the final keypoint error is not below the initialisation's;
  the residual RMS per coordinate is below ``LOW_RESIDUAL`` × σ̂ on noisy annotations (the fit follows
  the noise) or above ``HIGH_RESIDUAL`` × max(σ̂, 1 px) (it does not explain the annotations); a finger
  force above ``MAX_FORCE_MG`` × m|g|.

"Noisy" is σ̂ ≥ ``SIGMA_PRIOR_MIN_PX`` (0.5 px): below it the fit treats the annotations as clean (its
clean-data continuation, :func:`forceopt.fit.stages.refine.clean_continuation_runs`) and fits them near exactly,
whatever λ the evidence chose, so a vanishing residual is right there.

Notes (reported, not reasons: none predicts a large net-force error):
- a simulated frame with fewer than ``MIN_VISIBLE`` visible keypoints (its pose is pinned only by the
  dynamics);
- a friction-cone violation above ``CONE_TOL_MG`` × m|g|;
- more than ``MAX_OUTLIER_FRACTION`` of the annotations set aside as outliers;
- the annotation noise could not be estimated (no redundancy in the clip) and was assumed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from forceopt.fit.evidence import LAMBDA_GRID
from forceopt.fit.scales import SIGMA_PRIOR_MIN_PX

OK, SUSPECT, FAILED = "ok", "suspect", "failed"
LOW_RESIDUAL = 0.5
HIGH_RESIDUAL = 3.0
MAX_FORCE_MG = 20.0
CONE_TOL_MG = 5e-2  # a penalty leaves small violations (docs/notes.md); these are not a trust problem
MIN_VISIBLE = 3
MAX_OUTLIER_FRACTION = 0.1  # more outliers than this: the annotations themselves are doubtful
CONE_SHIFT_MAX = 0.05  # ~1.5× the median net-force error at 5 px on the paper benchmark
# the evidence's λ on noisy clips is bimodal, at its grid's top step or well inside the grid: two steps
# below the top lies in the gap between the two (results/fit_verdict.md)
LAMBDA_SMOOTH_MIN = float(LAMBDA_GRID[-3])


def residual_above_bound(residual_rms_px: float, sigma_px: float) -> bool:
    """The fit does not explain its annotations: residual RMS per coordinate above HIGH_RESIDUAL ×
    max(σ̂, 1 px) (px; a NaN residual is not above). The verdict's check, which the fit's cone stage and
    its rescue also use."""
    return bool(residual_rms_px > HIGH_RESIDUAL * max(sigma_px, 1.0))


@dataclass(frozen=True)
class Diagnostics:
    """The scalars a verdict is decided from (NaN where a fit has none); reported with the verdict.

    Attributes:
        kp_gain: final ÷ initial keypoint error (< 1: the fit gained).
        residual_ratio: residual RMS per coordinate ÷ σ̂.
        residual_max_ratio: the largest residual coordinate of an annotation kept, ÷ σ̂.
        residual_lag1: correlation of each keypoint coordinate's residual with its own in the next
            frame (visible pairs, frames 1..T−1): ≈ 0 for white noise, towards 1 for a motion the fit
            does not follow.
        net_force_rel_std: the fit's own predicted net-force error, √(Σ_t tr Cov_t) ÷ ‖ΣF̂‖ over all
            frames (:mod:`forceopt.fit.uncertainty`), the counterpart of ``net_force_rel_error``.
        lambda_smooth: the evidence's smoothness λ; lambda_edge: −1 / +1 when it is within one grid step
            of the grid's low / high end (:data:`forceopt.fit.evidence.LAMBDA_GRID`), else 0.
        evidence_sigma_ratio: the evidence's σ ÷ σ̂.
        cone_violation_mg: friction-cone violation ÷ m|g|; cone_shift: see :func:`diagnose`.
        max_force_mg: largest finger force ÷ m|g|.
        n_few_frames: simulated frames with fewer than MIN_VISIBLE visible keypoints.
        outlier_fraction: annotations set aside ÷ annotations.
        capped: the solver stopped at its iteration cap; sigma_px, sigma_at_floor, sigma_estimated: σ̂.
        kp_error_px, kp_error_init_px, weight_N (m|g|, N), n_outliers, n_annotations: the values the
            reasons quote.
    """

    kp_gain: float = float("nan")
    residual_ratio: float = float("nan")
    residual_lag1: float = float("nan")
    residual_max_ratio: float = float("nan")
    net_force_rel_std: float = float("nan")
    lambda_smooth: float = float("nan")
    lambda_edge: int = 0
    evidence_sigma_ratio: float = float("nan")
    cone_violation_mg: float = float("nan")
    cone_shift: float = float("nan")
    max_force_mg: float = float("nan")
    n_few_frames: int = 0
    first_few_frame: int = -1
    outlier_fraction: float = 0.0
    capped: bool = False
    sigma_px: float = float("nan")
    residual_rms_px: float = float("nan")
    sigma_at_floor: bool = False
    sigma_estimated: bool = True
    kp_error_px: float = float("nan")
    kp_error_init_px: float = float("nan")
    weight_N: float = float("nan")
    n_outliers: int = 0
    n_annotations: int = 0

    @classmethod
    def from_dict(cls, d: dict) -> Diagnostics:
        """The inverse of :meth:`to_dict` (None → NaN; keys it does not know are ignored)."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: float("nan") if v is None else v for k, v in d.items() if k in names})

    def to_dict(self) -> dict:
        """Strict-JSON scalars (NaN → None)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = None if isinstance(v, float) and not np.isfinite(v) else v
        return out


def residual_lag1(residual_px: np.ndarray, visible: np.ndarray) -> float:
    """Lag-1 correlation in time of the keypoint residuals: residual_px (T, N, 2) px (simulated −
    annotated), visible (T, N) bool; pairs of frames t, t+1 ≥ 1 where the keypoint is visible in both.
    NaN without such pairs."""
    r = np.where(visible[..., None], residual_px, np.nan)[1:]
    a, b = r[:-1], r[1:]
    both = np.isfinite(a) & np.isfinite(b)
    if not both.any():
        return float("nan")
    a, b = a[both], b[both]
    den = float(np.sqrt(np.sum(a * a) * np.sum(b * b)))
    return float(np.sum(a * b) / den) if den > 0 else float("nan")


def _rel_std(net_force_cov: np.ndarray | None, forces: np.ndarray) -> float:
    if net_force_cov is None or not np.isfinite(net_force_cov).all() or not forces.size:
        return float("nan")
    net = float(np.linalg.norm(forces.sum(1)))
    return float(np.sqrt(np.einsum("tii->", net_force_cov)) / net) if net > 0 else float("nan")


def _lambda_edge(lam: float) -> int:
    if not np.isfinite(lam):
        return 0
    lg = np.log10(np.asarray(LAMBDA_GRID))
    step = float(np.min(np.diff(lg)))
    x = np.log10(lam)
    return -1 if x < lg[0] + step * (1 + 1e-6) else (1 if x > lg[-1] - step * (1 + 1e-6) else 0)


@dataclass(frozen=True)
class Verdict:
    """label: "ok" | "suspect" | "failed"; reasons: one short sentence per failed check; notes: findings
    reported without making the fit suspect; diagnostics: what it was decided from (None: not given)."""

    label: str
    reasons: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    diagnostics: Diagnostics | None = None

    def to_dict(self) -> dict:
        out = {"verdict": self.label, "reasons": list(self.reasons), "notes": list(self.notes)}
        if self.diagnostics is not None:
            out["diagnostics"] = self.diagnostics.to_dict()
        return out


def diagnose(*, kp_error_px: float, kp_error_init_px: float, residual_rms_px: float, sigma_px: float,
             sigma_at_floor: bool, visible: np.ndarray, forces: np.ndarray, weight_N: float,
             cone_violation_N: float, n_outliers: int = 0, n_annotations: int = 0,
             sigma_estimated: bool = True, cone_shift: float = float("nan"), status: str = "",
             residual_px: np.ndarray | None = None, net_force_cov: np.ndarray | None = None,
             lambda_smooth: float = float("nan"), evidence_sigma_px: float = float("nan")) -> Diagnostics:
    """The :class:`Diagnostics` of a fit.

    Args:
        residual_rms_px: RMS of the per-coordinate keypoint residuals over visible points of frames 1..T−1.
        sigma_px: estimated annotation noise σ̂ (px per coordinate); sigma_at_floor: σ̂ is the floor;
        sigma_estimated: False when σ̂ was assumed because the clip carries no redundancy to measure it.
        visible: (T, N) bool; forces: (T−1, K, 3) N; weight_N: m|g|.
        cone_shift: how far the cone stage moved the net force, relative (NaN: it did not run;
            :attr:`forceopt.fit.result.FitResult.cone_shift`).
        status: the solver's ("max_iter": stopped at its cap); residual_px: (T, N, 2) simulated −
            annotated keypoints, px; net_force_cov: (T−1, 3, 3) N² (:mod:`forceopt.fit.uncertainty`);
            lambda_smooth, evidence_sigma_px: the evidence's choice (NaN: no evidence).
    """
    few = np.flatnonzero(visible[1:].sum(axis=1) < MIN_VISIBLE) + 1
    fmax = float(np.linalg.norm(forces, axis=-1).max()) if forces.size else 0.0
    lam = float("nan") if lambda_smooth is None else float(lambda_smooth)
    return Diagnostics(
        kp_gain=(kp_error_px / kp_error_init_px if np.isfinite(kp_error_init_px) and kp_error_init_px > 0
                 else float("nan")),
        residual_ratio=residual_rms_px / sigma_px,
        residual_lag1=float("nan") if residual_px is None else residual_lag1(residual_px, visible),
        residual_max_ratio=(float("nan") if residual_px is None or not visible[1:].any()
                            else float(np.abs(residual_px[1:][visible[1:]]).max()) / sigma_px),
        net_force_rel_std=_rel_std(net_force_cov, forces),
        lambda_smooth=lam, lambda_edge=_lambda_edge(lam),
        evidence_sigma_ratio=(float("nan") if evidence_sigma_px is None
                              else float(evidence_sigma_px) / sigma_px),
        cone_violation_mg=cone_violation_N / weight_N, cone_shift=float(cone_shift),
        max_force_mg=fmax / weight_N, n_few_frames=int(few.size),
        first_few_frame=int(few[0]) if few.size else -1,
        outlier_fraction=n_outliers / n_annotations if n_annotations else 0.0,
        capped=status == "max_iter", sigma_px=float(sigma_px), residual_rms_px=float(residual_rms_px),
        sigma_at_floor=bool(sigma_at_floor), sigma_estimated=bool(sigma_estimated),
        kp_error_px=float(kp_error_px), kp_error_init_px=float(kp_error_init_px), weight_N=float(weight_N),
        n_outliers=int(n_outliers), n_annotations=int(n_annotations))


def judge(*, solver_failed: bool, message: str, finite: bool, **fit) -> Verdict:
    """The verdict of the module docstring: ``failed`` on a solver failure (``message``) or a non-finite
    trajectory, else :func:`decide` on the :func:`diagnose` of ``fit`` (its keyword arguments)."""
    if solver_failed or not finite:
        return Verdict(FAILED, (f"solver failed: {message}" if solver_failed else "non-finite trajectory",))
    return decide(diagnose(**fit))


def decide(d: Diagnostics) -> Verdict:
    """The ``ok`` / ``suspect`` verdict of a finite fit from its diagnostics (the module docstring)."""
    reasons, notes = [], []
    if np.isfinite(d.kp_gain) and not d.kp_gain < 1:
        reasons.append(f"keypoint error {d.kp_error_px:.3g} px is not below the initialisation's "
                       f"{d.kp_error_init_px:.3g} px")
    if not d.sigma_estimated:
        notes.append(f"annotation noise not measurable (no frame with 4 keypoints, no track of 4 frames): "
                     f"assumed {d.sigma_px:.3g} px (set it with --noise-px)")
    elif d.sigma_px >= SIGMA_PRIOR_MIN_PX and d.residual_ratio < LOW_RESIDUAL:
        reasons.append(f"residual {d.residual_rms_px:.3g} px is below {LOW_RESIDUAL:g}× the estimated noise "
                       f"{d.sigma_px:.3g} px (fitting the noise)")
    if residual_above_bound(d.residual_rms_px, d.sigma_px):
        reasons.append(f"residual {d.residual_rms_px:.3g} px is above {HIGH_RESIDUAL:g}× the estimated noise "
                       f"{d.sigma_px:.3g} px")
    if d.max_force_mg > MAX_FORCE_MG:
        reasons.append(f"finger force {d.max_force_mg * d.weight_N:.3g} N is above {MAX_FORCE_MG:g}× the "
                       f"object's weight ({d.weight_N:.3g} N)")
    if d.outlier_fraction > MAX_OUTLIER_FRACTION:
        notes.append(f"{d.n_outliers} of {d.n_annotations} annotations set aside as outliers")
    if d.cone_shift > CONE_SHIFT_MAX:
        reasons.append(f"ill-conditioned: the friction cones moved the net force by "
                       f"{100 * d.cone_shift:.3g} % "
                       f"(the cones and the keypoints disagree, and rounding decides where the fit stops)")
    if d.lambda_smooth < LAMBDA_SMOOTH_MIN and d.sigma_px >= SIGMA_PRIOR_MIN_PX:
        reasons.append(f"the evidence chose a smoothness λ of {d.lambda_smooth:.3g}, below "
                       f"{LAMBDA_SMOOTH_MIN:.3g}: forces that change within the clip, which keypoints with "
                       f"{d.sigma_px:.3g} px of noise pin poorly")
    if d.n_few_frames:
        notes.append(f"{d.n_few_frames} frame(s) with fewer than {MIN_VISIBLE} visible keypoints "
                     f"(first: frame {d.first_few_frame})")
    if d.cone_violation_mg > CONE_TOL_MG:
        notes.append(f"friction-cone violation {d.cone_violation_mg * d.weight_N:.3g} N")
    return Verdict(SUSPECT if reasons else OK, tuple(reasons), tuple(notes), d)
