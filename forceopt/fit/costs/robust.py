"""Robust losses as residual *reweighting*, so a robust term stays a plain least-squares residual.

For a keypoint's 2D error e (px) with z = ‖e‖², a loss ρ(z) (ρ(z) ≈ z near 0) is written as the
residual r = w(z)·e with w(z) = √(ρ(z)/z), so that ½‖r‖² = ½ρ(z) — the same convention as
scipy.optimize.least_squares' ``loss``/``f_scale``, but applied to this term only (the priors stay
quadratic) and to each keypoint's 2D error as a whole (rotation-invariant in the image).
Jacobian: dr/de = w·I + 2 w'(z)·e eᵀ.

  soft_l1 (δ px): ρ = 2δ²(√(1 + z/δ²) − 1),  w² = 2 / (√(1 + z/δ²) + 1)   (smooth everywhere)
  huber   (δ px): ρ = z for z ≤ δ², 2δ√z − δ² beyond                        (C¹)
  cauchy  (δ px): ρ = δ² log(1 + z/δ²),  w² = log(1 + u)/u with u = z/δ²   (redescending: a far
                  click's pull falls as 1/‖e‖, soft_l1's stays constant — used by the refinement
                  stage, which starts inside the basin, as the loss is not convex)
  l2:             w = 1
"""

from __future__ import annotations

import numpy as np

from forceopt.fit.config import RobustLoss


def robust_weight(z: np.ndarray, loss: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(w(z), w'(z)) for squared norms z (...,) px², elementwise (see the module docstring)."""
    z = np.asarray(z, float)
    kind = RobustLoss.resolve(loss)
    d2 = scale * scale
    if kind is RobustLoss.L2:
        return np.ones_like(z), np.zeros_like(z)
    if kind is RobustLoss.SOFT_L1:
        s = np.sqrt(1.0 + z / d2)
        w = np.sqrt(2.0 / (s + 1.0))
        dw = -0.5 * np.sqrt(2.0) * (s + 1.0) ** -1.5 / (2.0 * d2 * s)
        return w, dw
    if kind is RobustLoss.CAUCHY:
        u = z / d2
        small = u < 1e-4  # series of log1p(u)/u and its derivative: the closed forms cancel there
        us = np.where(small, 1.0, u)
        f = np.where(small, 1.0 - u / 2.0 + u * u / 3.0, np.log1p(us) / us)
        df = np.where(small, -0.5 + 2.0 * u / 3.0, (us / (1.0 + us) - np.log1p(us)) / us ** 2)
        w = np.sqrt(f)
        return w, df / (2.0 * w * d2)
    # Huber: quadratic inside, linear outside; z_safe avoids 0-division in the unused branch.
    outside = z > d2
    zs = np.where(outside, z, d2)
    w_out = np.sqrt(2.0 * scale / np.sqrt(zs) - d2 / zs)
    dw_out = (-scale * zs**-1.5 + d2 / zs**2) / (2.0 * w_out)
    return np.where(outside, w_out, 1.0), np.where(outside, dw_out, 0.0)


def robustify(errors: np.ndarray, loss: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Robust residuals and their Jacobian w.r.t. the raw errors.

    Args:
        errors: (N, 2) raw keypoint errors, px.
    Returns:
        (r (N, 2), dr_de (N, 2, 2)).
    """
    z = np.einsum("ni,ni->n", errors, errors)
    w, dw = robust_weight(z, loss, scale)
    r = w[:, None] * errors
    J = w[:, None, None] * np.eye(2) + 2.0 * dw[:, None, None] * np.einsum("ni,nj->nij", errors, errors)
    return r, J
