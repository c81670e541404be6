"""The smoothness weight chosen by the data: the marginal likelihood (evidence) of λ, per sequence.

Read as a probabilistic model, the fit's cost is a Gaussian likelihood of the annotations (noise σ̂
per coordinate) times a Gaussian prior on the forces whose precision is the prior weights. Linearised
at the current solution x̂ (Gauss–Newton, r(x̂ + z) ≈ r₀ + J z), the evidence of a smoothness weight
w = λ·σ̂²/(m|g|)² has a closed form (MacKay's evidence framework / type-II maximum likelihood):

    −2 log p(y | w) = C*(w)/σ̂² − log det A(w) + log det (JᵀJ + A(w)) + const,
    A(w) = w·S + M,   C*(w) = min_z ‖r₀ + J z‖² + ‖r_p(w) + J_p(w) z‖²,

with J the data rows (reprojection, cone penalty), S the unit-weight smoothness curvature, M the
magnitude prior's, r_p/J_p the prior rows. The first term prefers weak priors, the two determinants
charge them for the volume of forces they allow: the optimum is the smoothness the clip's forces
actually have, judged against σ̂. Unlike a fixed λ it needs no tuning per dataset, and unlike the
discrepancy principle it does not need σ̂ to be exact (a σ̂ at its floor — noise-free data — just
makes every admissible w tiny, so the fit stays exact). The curvature is the same one the
uncertainty of :mod:`forceopt.fit.uncertainty` uses, so the weight and the reported covariance agree.

The noise σ is estimated jointly (within 0.5–4 × σ̂): with the magnitude prior's px² weight held (it only
pins the squeeze, which the data do not see), everything at a given px² weight w = λσ²/(m|g|)² is
independent of σ, −2 log p gains N·log σ² (N keypoint coordinates) and the misfit is C*/σ², so σ² = C*/N
in closed form — σ̂ from per-frame pose fits runs low on sparse clips.

Searched on a log grid (a 1-D problem in w; each point costs two Cholesky factorisations of an
(n_x, n_x) matrix, n_x ≈ 15 per frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LAMBDA_GRID = tuple(10.0 ** np.arange(0.0, 7.01, 0.25))  # dimensionless λ searched (forceopt.fit.scales)
# σ searched jointly, as multiples of the per-frame estimate σ̂: with 4–5 points a frame's PnP leaves 2–4
# residual degrees of freedom and σ̂ runs low on sparse clips, which makes the evidence trust the
# clicks too much. (1, 1) keeps σ̂ fixed.
SIGMA_RANGE = (0.5, 4.0)
DATA_TERMS = ("reprojection", "cone_penalty", "contact_anchor")
SMOOTH, MAGNITUDE = "smoothness", "magnitude"


@dataclass(frozen=True)
class EvidenceChoice:
    """lambda_smooth: the chosen dimensionless weight; w_smooth: the same in px²/N² (at ``sigma_px``);
    log_evidence: up to a constant, per λ of ``grid`` (each λ at its best σ; λ in ``grid``'s range);
    sigma_px: the annotation noise σ chosen with it, px per coordinate."""

    lambda_smooth: float
    w_smooth: float
    grid: tuple[float, ...]
    log_evidence: tuple[float, ...]
    sigma_px: float = float("nan")


def _logdet(a: np.ndarray) -> float:
    sign, val = np.linalg.slogdet(a)
    return float(val) if sign > 0 else -np.inf


def choose_smoothness(value, d_params_dx: np.ndarray, w_smooth_now: float, sigma_px: float, weight_N: float,
                      grid: tuple[float, ...] = LAMBDA_GRID,
                      sigma_range: tuple[float, float] = SIGMA_RANGE) -> EvidenceChoice | None:
    """The evidence-maximising smoothness weight at the linearisation ``value``.

    Args:
        value: :class:`forceopt.fit.objective.ObjectiveValue` with Jacobians, at x̂; its terms must include
            the smoothness prior at weight ``w_smooth_now`` > 0 (px²/N²).
        d_params_dx: (n_θ, n_x) the layout's dθ/dx at x̂.
        sigma_px: σ̂ (px per coordinate); weight_N: m|g| (N).
    Returns None when the terms carry no smoothness prior.
    """
    rows = {t.name: t for t in value.terms}
    if SMOOTH not in rows or not w_smooth_now > 0:
        return None
    data = [rows[n] for n in DATA_TERMS if n in rows]
    r0 = np.concatenate([t.values for t in data])
    J0 = np.concatenate([t.jacobian for t in data]) @ d_params_dx
    s = rows[SMOOTH]
    rs1, Js1 = s.values / np.sqrt(w_smooth_now), (s.jacobian @ d_params_dx) / np.sqrt(w_smooth_now)
    if MAGNITUDE in rows:
        rm, Jm = rows[MAGNITUDE].values, rows[MAGNITUDE].jacobian @ d_params_dx
    else:
        rm, Jm = np.zeros(0), np.zeros((0, J0.shape[1]))
    H0, g0 = J0.T @ J0, J0.T @ r0
    S, gs = Js1.T @ Js1, Js1.T @ rs1
    M, gm = Jm.T @ Jm, Jm.T @ rm
    n = H0.shape[0]
    jitter = 1e-12 * max(1.0, float(np.trace(H0)) / n) * np.eye(n)  # only keeps slogdet finite
    reproj = rows.get("reprojection")
    n_obs = 0 if reproj is None else int(np.count_nonzero(np.any(reproj.jacobian != 0, axis=1)))
    lo, hi = (sigma_px * f for f in sigma_range) if n_obs else (sigma_px, sigma_px)
    # w = λσ²/(m|g|)² is searched, σ profiled out in closed form: at a fixed px² weight w the solution,
    # the misfit C*(w) and both determinants do not depend on σ, so −2 log p = C*/σ² + N log σ² + … is
    # smallest at σ² = C*/N (kept within [lo, hi]). The grid in w covers λ ∈ grid at every σ in range.
    lg = np.log10(np.asarray(grid, float))
    step = float(np.min(np.diff(lg))) if lg.size > 1 else 1.0
    lw = np.arange(lg.min() + 2 * np.log10(lo / weight_N), lg.max() + 2 * np.log10(hi / weight_N) + step / 2, step)
    best, profile = None, []
    for w in 10.0 ** lw:
        A = w * S + M + jitter
        H = H0 + A
        z = -np.linalg.solve(H, g0 + w * gs + gm)
        c = (float(np.sum((r0 + J0 @ z) ** 2)) + w * float(np.sum((rs1 + Js1 @ z) ** 2))
             + float(np.sum((rm + Jm @ z) ** 2)))
        sig = float(np.clip(np.sqrt(c / n_obs), lo, hi)) if n_obs else sigma_px
        lam = w * weight_N ** 2 / sig ** 2
        if not grid[0] * (1 - 1e-9) <= lam <= grid[-1] * (1 + 1e-9):
            continue  # outside the λ range searched
        v = -0.5 * c / sig ** 2 - 0.5 * n_obs * np.log(sig ** 2) + 0.5 * _logdet(A) - 0.5 * _logdet(H)
        profile.append((lam, v))
        if best is None or v > best[2]:
            best = (lam, sig, v, w)
    if best is None:
        return None
    return EvidenceChoice(float(best[0]), float(best[3]), tuple(p[0] for p in profile),
                          tuple(float(p[1]) for p in profile), float(best[1]))
