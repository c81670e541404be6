"""The rigid-body primitives every integrator uses, once, in numpy, torch and CasADi side by side.

- ``skew``: cross-product matrices, ``skew(a) @ b = a × b``;
- constant maps that turn the quaternion algebra into one matmul: ``vec(R(q)) = vec(q qᵀ) @ ROTMAT_MAP``
  (unit XYZW q) and ``a ⊗ b = vec(a bᵀ) @ QUATMUL_MAP`` (Hamilton product);
- torque matrices: the torque of forces at body-fixed contacts is linear in the rotation matrix, so
  it is one small matmul per substep once a (3, 9) matrix is built per frame:
  world ``Σ (R c_i) × F_i = A_w · vec(R)`` (:func:`torque_matrices`, numpy) and body frame
  ``Rᵀ Σ (R c_i) × F_i = Σ c_i × (Rᵀ F_i) = A_b · vec(R)`` (:func:`body_torque_matrices`, torch or
  numpy);
- CasADi symbols (``*_ca``): quaternion product, rotation matrix, skew — what the CasADi backend
  and the fit's symbolic costs build on.

vec(R) is row-major (index 3·row + col); quaternions XYZW.
"""

from __future__ import annotations

import numpy as np


def _levi_civita() -> np.ndarray:
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    return eps


def _rotmat_map() -> np.ndarray:
    m = np.zeros((4, 4, 3, 3))
    x, y, z, w = range(4)

    def put(i, j, terms):
        for (a, b), coef in terms:
            m[a, b, i, j] += coef

    put(0, 0, [((w, w), 1), ((x, x), 1), ((y, y), -1), ((z, z), -1)])
    put(1, 1, [((w, w), 1), ((x, x), -1), ((y, y), 1), ((z, z), -1)])
    put(2, 2, [((w, w), 1), ((x, x), -1), ((y, y), -1), ((z, z), 1)])
    put(0, 1, [((x, y), 2), ((z, w), -2)])
    put(1, 0, [((x, y), 2), ((z, w), 2)])
    put(0, 2, [((x, z), 2), ((y, w), 2)])
    put(2, 0, [((x, z), 2), ((y, w), -2)])
    put(1, 2, [((y, z), 2), ((x, w), -2)])
    put(2, 1, [((y, z), 2), ((x, w), 2)])
    return m.reshape(16, 9)


def _quatmul_map() -> np.ndarray:
    t = np.zeros((4, 4, 4))
    x, y, z, w = range(4)
    for (i, j, k, s) in [
        (w, x, x, 1), (x, w, x, 1), (y, z, x, 1), (z, y, x, -1),
        (w, y, y, 1), (x, z, y, -1), (y, w, y, 1), (z, x, y, 1),
        (w, z, z, 1), (x, y, z, 1), (y, x, z, -1), (z, w, z, 1),
        (w, w, w, 1), (x, x, w, -1), (y, y, w, -1), (z, z, w, -1),
    ]:
        t[i, j, k] = s
    return t.reshape(16, 4)


LEVI_CIVITA = _levi_civita()  # (3, 3, 3): (a × b)_i = ε_ijk a_j b_k
ROTMAT_MAP = _rotmat_map()  # (16, 9): vec(R(q)) = vec(q qᵀ) @ M for unit XYZW q (homogeneous quadratic)
QUATMUL_MAP = _quatmul_map()  # (16, 4): a ⊗ b = vec(a bᵀ) @ T


# ------------------------------------------------------------------ numpy
def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices, ``skew(a) @ b = a × b`` (numpy)."""
    v = np.asarray(v, float)
    z = np.zeros_like(v[..., 0])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def torque_matrices(forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """(N, 3, 9) matrices A with ``Σ_i (R c_i) × F_i = A @ R.reshape(9)`` (world-frame torque, numpy).

    Args:
        forces: (N, K, 3) world frame, N.
        contacts: (N, K, 3) or (1, K, 3) body frame, m.
    From (R c) × F = ε_abd (R_bc c_c) F_d: A[a, b, c] = Σ_i ε_abd F_id c_ic — two matmuls
    (E_iab = Σ_d ε_abd F_id, then Σ_i E_iab c_ic), much faster than a 3-operand einsum.
    """
    e = forces @ LEVI_CIVITA.reshape(9, 3).T  # (N, K, 9): Σ_d ε_abd F_id
    a = np.swapaxes(e, -1, -2) @ contacts  # (N, 9, 3)
    return a.reshape(a.shape[:-2] + (3, 9))


# ------------------------------------------------------------------ torch (and numpy)
def body_torque_matrices(forces, contacts):
    """(..., 3, 9) A with body-frame torque ``Rᵀ Σ_i (R c_i) × F_i = c_i × (Rᵀ F_i) = A @ vec(R)``
    (torch tensors, or numpy arrays in -> numpy out).

    Args:
        forces: (..., K, 3) world frame, N.
        contacts: (..., K, 3) object frame, m (same leading dims as ``forces``).
    (c × RᵀF)_a = ε_abd c_b R_ed F_e, so A[a, e, d] = Σ_i ε_abd c_ib F_ie (vec(R) row-major: e·3+d).
    numpy: two matmuls (E_iad = Σ_b ε_abd c_ib, then Σ_i E_iad F_ie), as :func:`torque_matrices`.
    """
    if isinstance(forces, np.ndarray):
        e = contacts @ LEVI_CIVITA.transpose(1, 0, 2).reshape(3, 9)  # (..., K, 9): index a·3+d
        a = np.swapaxes(e, -1, -2) @ forces  # (..., 9, 3): [a·3+d, e]
        a = np.swapaxes(a.reshape(a.shape[:-2] + (3, 3, 3)), -1, -2)  # [a, e, d]
        return a.reshape(a.shape[:-3] + (3, 9))
    import torch

    eps = torch.as_tensor(LEVI_CIVITA, dtype=forces.dtype, device=forces.device)
    a = torch.einsum("abd,...ib,...ie->...aed", eps, contacts, forces)
    return a.reshape(a.shape[:-3] + (3, 9))


# ------------------------------------------------------------------ CasADi
def quat_multiply_ca(a, b):
    """Hamilton product a ⊗ b of (4,) XYZW quaternions (CasADi column vectors)."""
    import casadi as ca

    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def unitquat_to_rotmat_ca(q):
    """(3, 3) rotation of the unit XYZW quaternion q (4,) (CasADi; not renormalised)."""
    import casadi as ca

    x, y, z, w = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def quat_to_rotmat_ca(q):
    """(3, 3) rotation of any nonzero XYZW quaternion q (4,) (CasADi; normalised first)."""
    import casadi as ca

    return unitquat_to_rotmat_ca(q / ca.norm_2(q))


def skew_ca(v):
    """(3, 3) cross-product matrix of a CasADi (3,) vector."""
    import casadi as ca

    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


__all__ = ["LEVI_CIVITA", "QUATMUL_MAP", "ROTMAT_MAP", "body_torque_matrices", "quat_multiply_ca",
           "quat_to_rotmat_ca", "skew", "skew_ca", "torque_matrices", "unitquat_to_rotmat_ca"]
