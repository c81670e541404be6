"""Input checks shared by every simulator backend: one-line ForceoptErrors naming the input.

Backends call :func:`check_rollout_inputs` (one sample) or :func:`check_batch_inputs` (a batch) before
integrating and :func:`check_states_finite` after, so a bad shape, a NaN, a non-unit quaternion or a
blown-up rollout reads the same whatever the backend.
"""

from __future__ import annotations

import numpy as np

from forceopt.errors import ForceoptError, check_finite, check_shape
from forceopt.sim.base import STATE_DIM
from forceopt.sim.bodies import BodyBatch, refuse_grad

# A quaternion further than this from unit length is a caller's bug, not rounding; closer ones are
# renormalised (as the paper did after finite-difference perturbations).
QUAT_NORM_TOL = 1e-3


def as_array(name: str, x) -> np.ndarray:
    """``x`` (array, tensor without grad, nested lists) as float64 numpy; a one-line error naming it."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise ForceoptError(f"{name}: expected an array of numbers ({e})") from None


def check_state(name: str, state, batch_dims: int = 0) -> np.ndarray:
    """Validate states (*batch, 13) ``[p, q(xyzw), v, ω]``; returns them float64 with q renormalised."""
    s = as_array(name, state)
    check_shape(name, s, (None,) * batch_dims + (STATE_DIM,))
    check_finite(name, s)
    qn = np.linalg.norm(s[..., 3:7], axis=-1)
    bad = np.abs(qn - 1.0) > QUAT_NORM_TOL
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0]) if batch_dims else ()
        raise ForceoptError(f"{name}: quaternion (entries 3:7) must be unit, got norm {qn[idx]:.6g}"
                            + (f" at index {idx}" if idx else ""))
    s = s.copy()
    s[..., 3:7] /= qn[..., None]
    return s


def check_forces(name: str, forces, batch_dims: int = 0) -> np.ndarray:
    """Validate forces (*batch, T, K, 3), N world frame; returns float64."""
    f = as_array(name, forces)
    check_shape(name, f, (None,) * batch_dims + (None, None, 3))
    check_finite(name, f)
    return f


def check_contacts(name: str, contacts, n_contacts: int, batch_dims: int = 0) -> np.ndarray:
    """Validate contact points (*batch, K, 3) or (K, 3), m object frame; returns float64."""
    c = as_array(name, contacts)
    if c.ndim == 2:
        check_shape(name, c, (n_contacts, 3))
    else:
        check_shape(name, c, (None,) * batch_dims + (n_contacts, 3))
    check_finite(name, c)
    return c


def check_rollout_inputs(state0, forces, contacts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate one rollout's state0 (13,), forces (T, K, 3), contacts (K, 3); float64 copies."""
    s = check_state("state0", state0)
    f = check_forces("forces", forces)
    c = check_contacts("contacts", contacts, f.shape[1])
    return s, f, c


def check_frame_batch(states, forces, contacts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate N independent frames: states (N, 13), forces (N, K, 3), contacts (N, K, 3) or (K, 3)."""
    s = check_state("states", states, batch_dims=1)
    f = check_forces("forces", forces)
    if f.shape[0] != s.shape[0]:
        raise ForceoptError(f"forces: expected {s.shape[0]} frames (one per state), got {f.shape[0]}")
    c = check_contacts("contacts", contacts, f.shape[1], batch_dims=1)
    if c.ndim == 3 and c.shape[0] != s.shape[0]:
        raise ForceoptError(f"contacts: expected {s.shape[0]} sets (one per state), got {c.shape[0]}")
    return s, f, c


def check_states_finite(states, what: str = "rollout", chained: bool = True) -> None:
    """Raise naming the first frame at which states stopped being finite.

    Args:
        states: (*batch, T+1, 13) a rollout (row t is the state after frame t−1's forces) if
            ``chained``, else (N, 13) independent one-frame results (row i from input i).
    """
    s = as_array(what, states)
    bad = ~np.isfinite(s).all(axis=-1)
    if bad.any():
        idx = [int(i) for i in np.argwhere(bad)[0]]
        if chained:
            where = f"frame {idx[-1]} (after the forces of frame {idx[-1] - 1})"
            if len(idx) > 1:
                where += f" of sequence {tuple(idx[:-1])}"
        else:
            where = f"input {idx[0]}"
        raise ForceoptError(f"{what}: the state became non-finite at {where}; forces too large?")


def check_batch_inputs(bodies: BodyBatch, state0, forces, contacts, frames: bool = False):
    """Validate B samples for ``bodies`` (a BodyBatch of B; tensors that require grad refused):
    state0 (B, 13), forces (B, T, K, 3) N world, contacts (B, K, 3) or (K, 3) m object frame ->
    float64 copies: states (B, 13) (q renormalised), forces, contacts (B, K, 3). ``frames``: the
    states are N independent frames' (named "states" in errors)."""
    if not isinstance(bodies, BodyBatch):
        raise ForceoptError(f"bodies: expected a BodyBatch, got {type(bodies).__name__}")
    refuse_grad(state0=state0, forces=forces, contacts=contacts)
    name = "states" if frames else "state0"
    s = check_state(name, state0, batch_dims=1)
    f = check_forces("forces", forces, batch_dims=1)
    b = s.shape[0]
    if f.shape[0] != b:
        raise ForceoptError(f"forces: expected {b} samples (one per state), got {f.shape[0]}")
    c = check_contacts("contacts", contacts, f.shape[2], batch_dims=1)
    if c.ndim == 2:
        c = np.broadcast_to(c, (b,) + c.shape)
    elif c.shape[0] != b:
        raise ForceoptError(f"contacts: expected {b} sets (one per state), got {c.shape[0]}")
    if len(bodies) != b:
        raise ForceoptError(f"bodies: expected {b} bodies (one per sample), got {len(bodies)}")
    return s, f, c
