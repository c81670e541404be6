"""A rollout of the fit's physical parameters, and its Jacobian chained through time.

Any :class:`forceopt.sim.FrameModel` works (``step`` and ``linearise`` of one frame) — a backend's
``frame_model`` (the exact CasADi model, :class:`forceopt.sim.casadi_backend.CasadiFrameModel`, or
FD-PyBullet, :class:`forceopt.sim.finite_diff.FDFrameModel`). The chain is

    S_0 = [p0, q0, v0, ω0],   dS_0/dθ = [0; 0; I_6 on the velocity block]
    S_{t+1} = f(S_t, F_t, c),  dS_{t+1}/dθ = A_t dS_t/dθ + B_t dF_t/dθ + C_t dc/dθ
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.conventions import N_CONTACTS, STATE_DIM
from forceopt.fit.variables import PhysicalParams, contact_slice, force_slice, velocity_slice
from forceopt.sim.base import FrameModel

__all__ = ["FrameModel", "Trajectory", "initial_state", "simulate"]  # FrameModel: forceopt.sim's, re-exported


@dataclass(frozen=True)
class Trajectory:
    """Simulated states at every video frame.

    Attributes:
        states: (T, 13) world frame, SI; row 0 is the initial state.
        d_params: (T, 13, n_θ) Jacobian w.r.t. the flat :class:`PhysicalParams` vector, or None.
    """

    states: np.ndarray
    d_params: np.ndarray | None = None


def initial_state(state0: np.ndarray, velocity0: np.ndarray) -> np.ndarray:
    """(13,) the initial pose of ``state0`` with the velocity (6,) replaced."""
    s = np.asarray(state0, float).copy()
    s[7:13] = velocity0
    return s


def simulate(model: FrameModel, state0: np.ndarray, params: PhysicalParams,
             jacobian: bool = False) -> Trajectory:
    """Roll the frame model out from ``state0`` (13,) (its velocity replaced by ``params.velocity0``)
    under ``params``; with ``jacobian`` also the (T, 13, n_θ) chain of frame Jacobians."""
    T1 = params.n_transitions
    states = np.empty((T1 + 1, STATE_DIM))
    states[0] = initial_state(state0, params.velocity0)
    if not jacobian:
        for t in range(T1):
            states[t + 1] = model.step(states[t], params.forces[t], params.contacts)
        return Trajectory(states)

    n_theta = PhysicalParams.size(T1)
    fs, cs, vs = force_slice(T1), contact_slice(T1), velocity_slice(T1)
    d = np.zeros((T1 + 1, STATE_DIM, n_theta))
    d[0, 7:13, vs] = np.eye(6)
    nf = 3 * N_CONTACTS
    for t in range(T1):
        lin = model.linearise(states[t], params.forces[t], params.contacts)
        states[t + 1] = lin.next_state
        d[t + 1] = lin.d_state @ d[t]
        d[t + 1, :, fs.start + t * nf:fs.start + (t + 1) * nf] += lin.d_force
        d[t + 1, :, cs] += lin.d_contact
    return Trajectory(states, d)
