"""Gradient-safe numerical primitives, numpy and torch, in one place.

Every fragile operation (a norm at zero, a division by a norm) used by :mod:`forceopt.geometry` lives
here, so that autograd never sees ``sqrt(0)`` (whose derivative is inf, turning gradients into NaN).
Each primitive accepts a numpy array or a torch tensor and returns the same type.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-12
"""Below this norm a vector counts as zero (no physical length or quaternion in SI gets near it)."""


def is_torch(x) -> bool:
    """True when ``x`` is a torch tensor (torch is imported lazily by the callers that need it)."""
    return type(x).__module__.startswith("torch")


def safe_norm(x, eps: float = EPS):
    """Euclidean norm over the last axis, (..., D) -> (...), with a finite gradient at 0.

    The squared norm is clamped at eps² before the square root, so the value is ``max(|x|, eps)``
    and the gradient at (and near) the zero vector is 0 instead of NaN.
    """
    if is_torch(x):
        import torch

        return torch.sqrt(torch.clamp((x * x).sum(-1), min=eps * eps))
    return np.sqrt(np.maximum((x * x).sum(-1), eps * eps))


def safe_normalize(x, eps: float = EPS, fallback=None):
    """Unit vector along ``x`` (..., D) -> (..., D); gradient finite everywhere.

    Where ``|x| < eps`` the result is ``fallback`` (D,) (default: the zero vector), so a degenerate
    input yields a well-defined value instead of NaN.
    """
    n = safe_norm(x, eps)[..., None]
    out = x / n
    if fallback is None:
        return out
    if is_torch(x):
        import torch

        fb = torch.as_tensor(fallback, dtype=x.dtype, device=x.device).expand_as(x)
        return torch.where(n > eps, out, fb)
    return np.where(n > eps, out, np.broadcast_to(np.asarray(fallback, dtype=float), x.shape))
