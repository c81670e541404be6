"""Quaternion and rotation utilities, numpy and torch.

Conventions (kept everywhere in forceopt):
- quaternions are (x, y, z, w) — XYZW, as PyBullet, SciPy and roma use; "unitquat" in a name means the
  input is assumed unit (not re-normalised), "quat" means any quaternion;
- rotation matrices act on column vectors: ``x_world = R @ x_object``;
- rotation vectors are axis · angle, radians;
- composition ``quat_multiply(q1, q2)`` is the Hamilton product q1 ⊗ q2 = "apply q2, then q1".

Every function takes a numpy array or a torch tensor and returns the same type, batched over any
leading ``...`` dims. numpy goes through :class:`scipy.spatial.transform.Rotation`, torch through roma
(differentiable); both meet the batch dims in :func:`_batched`. Hand-written code is limited to what
those libraries lack (see the comments).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.errors import ForceoptError
from forceopt.geometry.safe import EPS, is_torch, safe_norm

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


def _batched(fn: Callable, x, in_tail: int, out_tail: tuple[int, ...]):
    """Apply ``fn`` (which takes a (N, *tail) array) to ``x`` (..., *tail), restoring the batch dims.

    Args:
        in_tail: number of trailing dims of one item of ``x`` (1 for (4,), 2 for (3, 3)).
        out_tail: shape of one item of the output.
    """
    lead = tuple(x.shape[: x.ndim - in_tail])
    flat = x.reshape((-1,) + tuple(x.shape[x.ndim - in_tail:]))
    out = fn(flat)
    return out.reshape(lead + out_tail)


def _check_last(name: str, x, size: int) -> None:
    if x.ndim < 1 or x.shape[-1] != size:
        raise ForceoptError(f"{name}: expected shape (..., {size}), got {tuple(x.shape)}")


# ---------------------------------------------------------------- algebra (any quaternion)
def quat_multiply(q1, q2):
    """Hamilton product q1 ⊗ q2 of (..., 4) XYZW quaternions (broadcast), (..., 4).

    For unit quaternions this is the rotation "q2 then q1" (scipy ``R(q1) * R(q2)``). Hand-written
    for numpy because scipy's Rotation normalises (and so cannot multiply non-unit quaternions).
    """
    _check_last("q1", q1, 4)
    _check_last("q2", q2, 4)
    if is_torch(q1) or is_torch(q2):
        import roma
        import torch

        a, b = torch.broadcast_tensors(torch.as_tensor(q1), torch.as_tensor(q2))
        return roma.quat_product(a, b)
    x1, y1, z1, w1 = np.moveaxis(np.asarray(q1, float), -1, 0)
    x2, y2, z2, w2 = np.moveaxis(np.asarray(q2, float), -1, 0)
    return np.stack([
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    ], axis=-1)


def quat_conjugate(q):
    """Conjugate (-x, -y, -z, w) of (..., 4) XYZW quaternions; the inverse for unit ones."""
    _check_last("q", q, 4)
    if is_torch(q):
        import roma

        return roma.quat_conjugation(q)
    sign = np.array([-1.0, -1.0, -1.0, 1.0])
    return np.asarray(q, float) * sign


def quat_normalize(q, eps: float = EPS):
    """Unit quaternion (..., 4) XYZW along ``q``; the identity where ``|q| < eps``.

    Safe near zero: value and gradient are finite for every input (see :mod:`forceopt.geometry.safe`).
    """
    _check_last("q", q, 4)
    n = safe_norm(q, eps)[..., None]
    if is_torch(q):
        import torch

        ident = torch.as_tensor(IDENTITY_QUAT, dtype=q.dtype, device=q.device).expand_as(q)
        return torch.where(n > eps, q / n, ident)
    q = np.asarray(q, float)
    return np.where(n > eps, q / n, np.broadcast_to(IDENTITY_QUAT, q.shape))


def quat_canonical(q):
    """The same rotation with w ≥ 0 (the sign-ambiguity of q and -q resolved), (..., 4) XYZW.

    Exactly w = 0 is left as is (both signs are then equally canonical).
    """
    _check_last("q", q, 4)
    if is_torch(q):
        import torch

        return torch.where(q[..., 3:4] < 0, -q, q)
    q = np.asarray(q, float)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_distance(q1, q2):
    """The paper's rotation error 1 − ⟨q1, q2⟩² of unit (..., 4) XYZW quaternions, (...,), in [0, 1].

    Sign-invariant (q and -q are the same rotation): 0 for equal rotations, 1 for rotations 180° apart;
    equals sin²(θ/2) for a relative rotation angle θ.
    """
    _check_last("q1", q1, 4)
    _check_last("q2", q2, 4)
    dot = (q1 * q2).sum(-1)
    d = 1.0 - dot * dot
    if is_torch(d):
        import torch

        return torch.clamp(d, 0.0, 1.0)
    return np.clip(d, 0.0, 1.0)


def quat_apply(q, v):
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4) XYZW (broadcast), (..., 3)."""
    _check_last("q", q, 4)
    _check_last("v", v, 3)
    R = unitquat_to_rotmat(q)
    return (R @ v[..., None])[..., 0]


# ---------------------------------------------------------------- conversions (unit quaternions)
def unitquat_to_rotmat(q):
    """(..., 4) unit XYZW quaternions -> (..., 3, 3) rotation matrices (column-vector convention)."""
    _check_last("q", q, 4)
    if is_torch(q):
        import roma

        return _batched(roma.unitquat_to_rotmat, q, 1, (3, 3))
    return _batched(lambda f: Rotation.from_quat(f).as_matrix(), np.asarray(q, float), 1, (3, 3))


def rotmat_to_unitquat(R):
    """(..., 3, 3) rotation matrices -> (..., 4) unit XYZW quaternions (sign as the library picks)."""
    if R.ndim < 2 or tuple(R.shape[-2:]) != (3, 3):
        raise ForceoptError(f"R: expected shape (..., 3, 3), got {tuple(R.shape)}")
    if is_torch(R):
        import roma

        return _batched(roma.rotmat_to_unitquat, R, 2, (4,))
    return _batched(lambda f: Rotation.from_matrix(f).as_quat(), np.asarray(R, float), 2, (4,))


def rotvec_to_unitquat(rotvec):
    """(..., 3) rotation vectors (axis·angle, rad) -> (..., 4) unit XYZW quaternions (w ≥ 0 for |θ| ≤ π)."""
    _check_last("rotvec", rotvec, 3)
    if is_torch(rotvec):
        import roma

        return _batched(roma.rotvec_to_unitquat, rotvec, 1, (4,))
    return _batched(lambda f: Rotation.from_rotvec(f).as_quat(canonical=False), np.asarray(rotvec, float),
                    1, (4,))


def unitquat_to_rotvec(q):
    """(..., 4) unit XYZW quaternions -> (..., 3) rotation vectors of the shortest arc (|θ| ≤ π)."""
    _check_last("q", q, 4)
    if is_torch(q):
        import roma

        return _batched(roma.unitquat_to_rotvec, q, 1, (3,))
    return _batched(lambda f: Rotation.from_quat(f).as_rotvec(), np.asarray(q, float), 1, (3,))


def random_unitquat(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 4) unit XYZW quaternions uniform over SO(3), w ≥ 0, drawn from ``rng`` only."""
    if not isinstance(rng, np.random.Generator):
        raise ForceoptError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if int(n) < 0:
        raise ForceoptError(f"n: must be >= 0, got {n}")
    # A normalised 4D Gaussian is uniform on S³, hence on SO(3); every draw comes from `rng`.
    g = rng.standard_normal((int(n), 4))
    return quat_canonical(g / np.linalg.norm(g, axis=-1, keepdims=True))
