"""Per-frame uncertainty of the net wrench, from the curvature of the objective at the solution.

Gauss–Newton / Laplace: near the optimum the cost (px², residuals r(x) in px) is ½‖r‖² ≈ const +
½ (x − x̂)ᵀ JᵀJ (x − x̂). With annotation noise σ̂ per coordinate and the priors read as Gaussian
(their weights already carry σ̂², :mod:`forceopt.fit.scales`), the posterior covariance of the decision
vector is σ̂² (JᵀJ)⁻¹. The net force of frame t is the sum of its finger forces and the net torque
about the COM is Σ_k (R_t c_k) × F_tk (R_t the rotation at the frame's start, the lever arm held
fixed: its own dependence on earlier forces is second order in the covariance), so both are linear
maps of the forces and their (3, 3) covariances follow by propagation. The split between fingers is
decided by the priors alone; only the net wrench's uncertainty is data-driven, and only it is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.fit.variables import force_slice

CHI2_3_95 = 7.814727903251178  # 95 % quantile of χ² with 3 degrees of freedom


@dataclass(frozen=True)
class WrenchUncertainty:
    """Covariances per transition t = 0..T−2, world frame.

    Attributes:
        net_force_cov: (T−1, 3, 3) N².
        net_torque_cov: (T−1, 3, 3) (N·m)².
        sigma_px: the σ̂ it is scaled by, px per coordinate.
    """

    net_force_cov: np.ndarray
    net_torque_cov: np.ndarray
    sigma_px: float

    def net_force_std(self) -> np.ndarray:
        """(T−1, 3) N, the marginal standard deviations."""
        return np.sqrt(np.maximum(np.einsum("tii->ti", self.net_force_cov), 0.0))

    def net_torque_std(self) -> np.ndarray:
        """(T−1, 3) N·m."""
        return np.sqrt(np.maximum(np.einsum("tii->ti", self.net_torque_cov), 0.0))

    def force_inside_95(self, estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
        """(T−1,) bool: the true net force (T−1, 3) lies inside the 95 % ellipsoid around the estimate."""
        return inside_95(self.net_force_cov, np.asarray(estimate) - np.asarray(truth))

    def torque_inside_95(self, estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
        return inside_95(self.net_torque_cov, np.asarray(estimate) - np.asarray(truth))


def inside_95(cov: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(T,) bool: each difference d (T, 3) lies inside the 95 % ellipsoid of its covariance cov (T, 3, 3)."""
    out = np.zeros(d.shape[0], dtype=bool)
    for t in range(d.shape[0]):
        m2 = d[t] @ np.linalg.lstsq(cov[t], d[t], rcond=None)[0]
        out[t] = bool(m2 <= CHI2_3_95)
    return out


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def wrench_uncertainty(jacobian_x: np.ndarray, d_params_dx: np.ndarray, n_transitions: int, contacts: np.ndarray,
                       quats: np.ndarray, sigma_px: float) -> WrenchUncertainty:
    """The module docstring's covariances.

    Args:
        jacobian_x: (m, n_x) d residuals (px) / d decision vector, at the solution.
        d_params_dx: (n_θ, n_x) d physical parameters / d decision vector (θ's forces come first).
        n_transitions: T−1; contacts: (K, 3) object frame, m; quats: (T−1, 4) xyzw at each frame's start.
        sigma_px: σ̂.
    """
    JtJ = jacobian_x.T @ jacobian_x
    cov_x = sigma_px ** 2 * np.linalg.pinv(JtJ, rcond=1e-12, hermitian=True)
    D = d_params_dx[force_slice(n_transitions)]  # (T−1·K·3, n_x)
    cov_f = D @ cov_x @ D.T
    K = contacts.shape[0]
    R = Rotation.from_quat(quats).as_matrix()
    fc = np.zeros((n_transitions, 3, 3))
    tc = np.zeros((n_transitions, 3, 3))
    for t in range(n_transitions):
        block = slice(t * K * 3, (t + 1) * K * 3)
        C = cov_f[block, block]
        A = np.tile(np.eye(3), (1, K))  # net force = Σ_k F_k
        B = np.hstack([_skew(R[t] @ contacts[k]) for k in range(K)])  # net torque = Σ_k r_k × F_k
        fc[t] = A @ C @ A.T
        tc[t] = B @ C @ B.T
    return WrenchUncertainty(fc, tc, float(sigma_px))
