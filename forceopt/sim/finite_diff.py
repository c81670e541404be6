"""Finite-difference Jacobians of video-frame steps, for any backend, batched.

A frame step maps (state (13,), forces (K, 3) N world, contacts (K, 3) m object frame) to the next
state (13,). Derivatives are w.r.t. the raw 13 state numbers *with the quaternion renormalised after
perturbation*, as the paper did: column j of ``d_state`` is (f(n(x + h e_j)) − f(n(x − h e_j))) / 2h
where n renormalises q. The torch backend's exact Jacobian differentiates the same composite f∘n, so
the two agree to O(h²) (plus rounding/h). Forces and contacts are flattened row-major: column
3·i + a is component a of contact i.

Two schemes, both evaluating *all* perturbations of *all* N frames in one backend ``step_frames``
call (PyBullet groups them by object inside one tight loop; the torch backend runs them as one batch):

- central (the paper's eq. 2): 1 + 2·(13 + 6K) = 87 steps per frame;
- the authors' release: one-sided differences with a random sign per input, (f(x + s h e_j) − f(x))
  / (s h), s = ±1 — 1 + 13 + 6K = 44 steps per frame.

Output quaternions are sign-continuous with the input's (see the PyBullet backend), so perturbed
steps never differ by a sign flip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from forceopt.errors import ForceoptError, check_positive
from forceopt.sim.base import STATE_DIM, SimConfig
from forceopt.sim.validate import check_contacts, check_forces, check_frame_batch, check_state


@dataclass(frozen=True)
class FDSteps:
    """Finite-difference steps (the paper's: h_s = h_f = 0.01, h_c = 0.05).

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


def n_inputs(n_contacts: int) -> int:
    """Number of differentiated inputs of one frame: 13 state + 3K force + 3K contact numbers."""
    return STATE_DIM + 6 * n_contacts


def _perturbed(s: np.ndarray, f: np.ndarray, c: np.ndarray, steps: FDSteps, signs: np.ndarray):
    """Inputs of the perturbed steps of N frames, frame-major: for frame i, row 0 the unperturbed
    input, then for every input j and every sign of ``signs`` (N, n_in, m) one row x + sign·h_j e_j
    (q renormalised). Returns states (N·R, 13), forces (N·R, K, 3), contacts (N·R, K, 3), R = 1 + m·n_in."""
    n, k = f.shape[0], f.shape[1]
    n_in, m = n_inputs(k), signs.shape[2]
    r = 1 + m * n_in
    h = np.concatenate([np.full(STATE_DIM, steps.state), np.full(3 * k, steps.force),
                        np.full(3 * k, steps.contact)])
    x = np.concatenate([s, f.reshape(n, -1), c.reshape(n, -1)], axis=1)  # (N, n_in)
    xs = np.repeat(x[:, None], r, axis=1)  # (N, R, n_in)
    delta = np.zeros((n, n_in, m, n_in))
    idx = np.arange(n_in)
    delta[:, idx, :, idx] = (signs * h[None, :, None]).transpose(1, 0, 2)
    xs[:, 1:] += delta.reshape(n, n_in * m, n_in)
    xs = xs.reshape(n * r, n_in)
    q = xs[:, 3:7]
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # the paper's renormalisation after perturbation
    return (xs[:, :STATE_DIM], xs[:, STATE_DIM:STATE_DIM + 3 * k].reshape(-1, k, 3),
            xs[:, STATE_DIM + 3 * k:].reshape(-1, k, 3)), h


def _step_numpy(sim, bodies, s, f, c) -> np.ndarray:
    with torch.no_grad():
        out = sim.step_frames(bodies, s, f, c)
    if isinstance(out, torch.Tensor):
        out = out.detach().cpu().double().numpy()
    return np.asarray(out, float)


def _frame_batch(bodies, states, forces, contacts):
    s, f, c = check_frame_batch(states, forces, contacts)
    if c.ndim == 2:
        c = np.broadcast_to(c, (f.shape[0],) + c.shape)
    if len(bodies) != s.shape[0]:
        raise ForceoptError(f"bodies: expected {s.shape[0]} bodies (one per frame), got {len(bodies)}")
    return s, f, c


def fd_frame_jacobians(sim, bodies, states, forces, contacts, steps: FDSteps = FDSteps()) -> FrameJacobian:
    """Central-difference Jacobians of N independent frames on backend ``sim``, in ONE
    ``sim.step_frames`` call of 87·N frames.

    Args:
        sim: a backend (:func:`forceopt.sim.make_simulator`).
        bodies: N bodies (:class:`forceopt.sim.bodies.BodyBatch`), one per frame.
        states: (N, 13); forces: (N, K, 3) N world; contacts: (N, K, 3) or (K, 3) m object frame.
    Returns:
        FrameJacobian of float64 arrays (N, 13), (N, 13, 13), (N, 13, 3K), (N, 13, 3K).
    """
    s, f, c = _frame_batch(bodies, states, forces, contacts)
    n, k = f.shape[0], f.shape[1]
    n_in = n_inputs(k)
    signs = np.broadcast_to(np.array([1.0, -1.0]), (n, n_in, 2))
    (ps, pf, pc), h = _perturbed(s, f, c, steps, signs)
    r = 1 + 2 * n_in
    out = _step_numpy(sim, bodies.repeat_interleave(r), ps, pf, pc).reshape(n, r, STATE_DIM)
    jac = (out[:, 1::2] - out[:, 2::2]).transpose(0, 2, 1) / (2 * h)  # (N, 13, n_in)
    return _split(out[:, 0], jac, k)


def authors_frame_jacobians(sim, bodies, states, forces, contacts, generator: torch.Generator,
                            steps: FDSteps = FDSteps()) -> FrameJacobian:
    """The authors' one-sided differences with a random sign per input (drawn from ``generator``):
    44 steps per frame (1 + 13 + 6K), all N frames in one ``sim.step_frames`` call. Same
    arguments and result as :func:`fd_frame_jacobians`."""
    s, f, c = _frame_batch(bodies, states, forces, contacts)
    n, k = f.shape[0], f.shape[1]
    n_in = n_inputs(k)
    draw = torch.randint(0, 2, (n, n_in, 1), generator=generator).numpy()
    signs = np.where(draw == 1, 1.0, -1.0)
    (ps, pf, pc), h = _perturbed(s, f, c, steps, signs)
    r = 1 + n_in
    out = _step_numpy(sim, bodies.repeat_interleave(r), ps, pf, pc).reshape(n, r, STATE_DIM)
    jac = (out[:, 1:] - out[:, :1]).transpose(0, 2, 1) / (signs[:, :, 0] * h)[:, None, :]
    return _split(out[:, 0], jac, k)


def _split(value: np.ndarray, jac: np.ndarray, k: int) -> FrameJacobian:
    return FrameJacobian(value, jac[:, :, :STATE_DIM], jac[:, :, STATE_DIM:STATE_DIM + 3 * k],
                         jac[:, :, STATE_DIM + 3 * k:])


def fd_frame_jacobian(sim, obj, state, forces, contacts, config: SimConfig,
                      steps: FDSteps = FDSteps()) -> FrameJacobian:
    """Central-difference Jacobian of one frame of ``obj``: state (13,), forces (K, 3) N world,
    contacts (K, 3) m object frame -> FrameJacobian of (13,), (13, 13), (13, 3K), (13, 3K)."""
    from forceopt.sim.bodies import BodyBatch

    s = check_state("state", state)
    f = check_forces("forces", np.asarray(forces, float)[None])[0]
    c = check_contacts("contacts", contacts, f.shape[0])
    if c.ndim != 2:
        raise ForceoptError(f"contacts: expected shape ({f.shape[0]}, 3), got {c.shape}")
    bodies = sim._object_bodies(obj, config) if hasattr(sim, "_object_bodies") else \
        BodyBatch.from_objects([obj], config)
    j = fd_frame_jacobians(sim, bodies, s[None], f[None], c, steps)
    return FrameJacobian(j.next_state[0], j.d_state[0], j.d_force[0], j.d_contact[0])


def frame_jacobian(sim, obj, state, forces, contacts, config: SimConfig) -> FrameJacobian:
    """Backend ``sim``'s own Jacobian of one frame of ``obj`` (exact for torch/casadi, central
    differences with the paper's steps for pybullet): state (13,), forces (K, 3), contacts (K, 3)."""
    from forceopt.sim.bodies import BodyBatch

    s = check_state("state", state)
    f = check_forces("forces", np.asarray(forces, float)[None])[0]
    c = check_contacts("contacts", contacts, f.shape[0])
    j = sim.frame_jacobians(BodyBatch.from_objects([obj], config), s[None], f[None], c)
    return FrameJacobian(j.next_state[0], j.d_state[0], j.d_force[0], j.d_contact[0])


class FDFrameModel:
    """One object's frame dynamics on a backend with central-difference Jacobians — the paper's way
    (PyBullet rollouts, 87 per linearisation, one batched ``step_frames`` call).

    Same interface as :class:`forceopt.sim.casadi_backend.CasadiFrameModel` (``step``, ``linearise``);
    picklable (PyBullet state is recreated lazily in each process by the backend).
    """

    def __init__(self, sim, obj, config: SimConfig, steps: FDSteps | None = None):
        from forceopt.sim.bodies import BodyBatch

        self.sim, self.obj, self.config = sim, obj, config
        self.steps = steps or FDSteps()
        self.name = sim.name
        self._bodies = BodyBatch.from_objects([obj], config)

    def step(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """Next frame's state (13,) from state (13,), forces (K, 3) N world, contacts (K, 3) object."""
        return self.sim.step_frame_object(self.obj, state, forces, contacts, self.config)

    def linearise(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> FrameJacobian:
        return fd_frame_jacobian(self.sim, self.obj, state, forces, contacts, self.config, self.steps)


class JacobianFrameModel:
    """One object's frame dynamics on a backend with its own frame Jacobians (``frame_jacobians``:
    autograd for torch): the :class:`forceopt.sim.base.FrameModel` of a backend without a dedicated one."""

    def __init__(self, sim, obj, config: SimConfig):
        self.sim, self.obj, self.config = sim, obj, config
        self.name = sim.name

    def step(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """Next frame's state (13,) from state (13,), forces (K, 3) N world, contacts (K, 3) object."""
        return self.sim.step_frame_object(self.obj, state, forces, contacts, self.config)

    def linearise(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> FrameJacobian:
        return frame_jacobian(self.sim, self.obj, state, forces, contacts, self.config)
