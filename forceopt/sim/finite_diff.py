"""Jacobians of ONE video-frame step: the paper's central finite differences, for any backend, and
the exact autograd Jacobian of the replica, both as a :class:`FrameJacobian`.

The step maps (state (13,), forces (K, 3) N world, contacts (K, 3) m object frame) to the next
state (13,). Derivatives are w.r.t. the raw 13 state numbers *with the quaternion renormalised after
perturbation*, as the paper did: column j of ``d_state`` is (f(n(x + h e_j)) − f(n(x − h e_j))) / 2h
where n renormalises q. The autograd Jacobian differentiates the same composite f∘n, so the two agree
to O(h²) (plus rounding/h). Forces and contacts are flattened row-major: column 3·i + a is
component a of contact i.

Output quaternions are sign-continuous with the input's (see the PyBullet backend), so perturbed
rollouts never differ by a sign flip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from forceopt.errors import ForceoptError, check_positive
from forceopt.sim.base import STATE_DIM, SimConfig
from forceopt.sim.validate import check_contacts, check_forces, check_state


@dataclass(frozen=True)
class FDSteps:
    """Central-difference steps (the paper's: h_s = h_f = 0.01, h_c = 0.05).

    Attributes:
        state: step on every state entry (m, unit quaternion, m/s, rad/s alike).
        force: N.
        contact: m.
    """

    state: float = 0.01
    force: float = 0.01
    contact: float = 0.05

    def __post_init__(self):
        for name in ("state", "force", "contact"):
            check_positive(f"FDSteps.{name}", float(getattr(self, name)))


@dataclass(frozen=True)
class FrameJacobian:
    """One frame step and its derivatives (leading batch dims ``...`` for the batched variants).

    Attributes:
        next_state: (..., 13) the unperturbed next state.
        d_state: (..., 13, 13) ∂next_state/∂state.
        d_force: (..., 13, 3K) ∂next_state/∂forces (flattened row-major).
        d_contact: (..., 13, 3K) ∂next_state/∂contacts (flattened row-major).
    """

    next_state: np.ndarray
    d_state: np.ndarray
    d_force: np.ndarray
    d_contact: np.ndarray


def _frame_inputs(state, forces, contacts):
    s = check_state("state", state)
    f = check_forces("forces", np.asarray(forces, float)[None])[0]
    c = check_contacts("contacts", contacts, f.shape[0])
    if c.ndim != 2:
        raise ForceoptError(f"contacts: expected shape ({f.shape[0]}, 3), got {c.shape}")
    return s, f, c


def fd_frame_jacobian(sim, obj, state, forces, contacts, config: SimConfig,
                      steps: FDSteps = FDSteps()) -> FrameJacobian:
    """Central-difference Jacobian of one frame on backend ``sim`` (1 + 2·(13 + 6K) one-frame steps).

    Args:
        sim: a backend with ``step_frames`` (one batched call: PyBullet's tight loop, the replica's
            batch) or at least ``step_frame``.
        state: (13,) ``[p, q(xyzw), v, ω]`` world frame.
        forces: (K, 3) world frame, N.  contacts: (K, 3) object frame, m.
    """
    s, f, c = _frame_inputs(state, forces, contacts)
    k = f.shape[0]
    n_in = STATE_DIM + 6 * k
    n = 1 + 2 * n_in
    states = np.tile(s, (n, 1))
    frc = np.tile(f, (n, 1, 1))
    con = np.tile(c, (n, 1, 1))
    sign = np.array([1.0, -1.0])
    for j in range(STATE_DIM):
        states[1 + 2 * j: 3 + 2 * j, j] += sign * steps.state
    q = states[:, 3:7]
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # the paper's renormalisation after perturbation
    base = 1 + 2 * STATE_DIM
    for j in range(3 * k):
        frc[base + 2 * j: base + 2 * j + 2].reshape(2, -1)[:, j] += sign * steps.force
        con[base + 6 * k + 2 * j: base + 6 * k + 2 * j + 2].reshape(2, -1)[:, j] += sign * steps.contact
    if hasattr(sim, "step_frames"):
        out = sim.step_frames(obj, states, frc, con, config)
    else:
        out = np.stack([sim.step_frame(obj, states[i], frc[i], con[i], config) for i in range(n)])
    diff = (out[1::2] - out[2::2]).T  # (13, n_in): f(x + h) − f(x − h)
    h = np.concatenate([np.full(STATE_DIM, steps.state), np.full(3 * k, steps.force),
                        np.full(3 * k, steps.contact)])
    jac = diff / (2 * h)
    return FrameJacobian(out[0], jac[:, :STATE_DIM], jac[:, STATE_DIM:STATE_DIM + 3 * k],
                         jac[:, STATE_DIM + 3 * k:])


def replica_frame_jacobians(replica, obj, states, forces, contacts, config: SimConfig) -> FrameJacobian:
    """Exact (autograd) Jacobians of N independent frames through the torch replica.

    Args:
        replica: a :class:`forceopt.sim.replica.ReplicaSimulator`.
        states: (N, 13); forces: (N, K, 3) N world; contacts: (N, K, 3) or (K, 3) m object frame.
    Returns:
        FrameJacobian with arrays (N, 13), (N, 13, 13), (N, 13, 3K), (N, 13, 3K).
    One forward of batch 13·N (each output row's inputs replicated) and one backward.
    """
    s = check_state("states", states, batch_dims=1)
    f = check_forces("forces", forces)
    c = check_contacts("contacts", contacts, f.shape[1], batch_dims=1)
    n, k = f.shape[0], f.shape[1]
    if c.ndim == 2:
        c = np.broadcast_to(c, (n, k, 3))
    dtype = replica.dtype
    rep = STATE_DIM
    s_t = torch.tensor(np.repeat(s, rep, axis=0), dtype=dtype, requires_grad=True)
    f_t = torch.tensor(np.repeat(f, rep, axis=0), dtype=dtype, requires_grad=True)
    c_t = torch.tensor(np.repeat(c, rep, axis=0), dtype=dtype, requires_grad=True)
    nxt = replica.rollout_torch(obj, s_t, f_t[:, None], c_t, config)[:, 1]  # (13N, 13)
    select = torch.eye(rep, dtype=dtype).repeat(n, 1)  # copy r of a frame differentiates output r
    gs, gf, gc = torch.autograd.grad((nxt * select).sum(), (s_t, f_t, c_t))
    value = nxt.detach().reshape(n, rep, rep)[:, 0].numpy()
    return FrameJacobian(value, gs.reshape(n, rep, rep).numpy(), gf.reshape(n, rep, 3 * k).numpy(),
                         gc.reshape(n, rep, 3 * k).numpy())


def replica_frame_jacobian(replica, obj, state, forces, contacts, config: SimConfig) -> FrameJacobian:
    """Exact Jacobian of one frame (state (13,), forces (K, 3), contacts (K, 3)) via the replica."""
    s, f, c = _frame_inputs(state, forces, contacts)
    j = replica_frame_jacobians(replica, obj, s[None], f[None], c, config)
    return FrameJacobian(j.next_state[0], j.d_state[0], j.d_force[0], j.d_contact[0])
