"""Decision variables of a fit and their packing into one vector x.

Two levels:

- :class:`PhysicalParams` θ: what the simulator consumes — forces (T−1, K, 3) world frame N, contacts
  (K, 3) object frame m, initial velocity (6,) ``[v (m/s), ω (rad/s)]`` world frame. Its flat vector
  is ``[forces.ravel(), contacts.ravel(), velocity0]``.
- :class:`VariableLayout`: the decision vector x and the map θ(x) with its Jacobian dθ/dx. Blocks of x:
    forces:   m variables per finger per frame through a force parameterisation of
              :mod:`forceopt.fit.cone` (world components for IPOPT, which keeps the friction cone as
              constraints; a smooth map onto the cone, or pyramid weights ≥ 0, for least_squares).
    contacts: optional tangent-plane offsets (2 per finger, m) around reference surface points
              c0: c = c0 + t1·u1 + t2·u2. The fit re-projects c onto the mesh and re-linearises
              (see :func:`forceopt.fit.pipeline.fit_sequence`), which keeps the contacts on the surface.
    velocity: optional (v0, ω0) (6,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.conventions import N_CONTACTS
from forceopt.errors import check_shape

K = N_CONTACTS


@dataclass(frozen=True)
class PhysicalParams:
    """What a rollout needs beyond the initial pose (shapes in the module docstring)."""

    forces: np.ndarray
    contacts: np.ndarray
    velocity0: np.ndarray

    def __post_init__(self):
        check_shape("forces", self.forces, (None, K, 3))
        check_shape("contacts", self.contacts, (K, 3))
        check_shape("velocity0", self.velocity0, (6,))

    @property
    def n_transitions(self) -> int:
        return self.forces.shape[0]

    def to_vector(self) -> np.ndarray:
        return np.concatenate([self.forces.ravel(), self.contacts.ravel(), self.velocity0])

    @staticmethod
    def size(n_transitions: int) -> int:
        return n_transitions * K * 3 + K * 3 + 6

    @classmethod
    def from_vector(cls, theta: np.ndarray, n_transitions: int) -> PhysicalParams:
        nf = n_transitions * K * 3
        return cls(theta[:nf].reshape(n_transitions, K, 3), theta[nf:nf + 3 * K].reshape(K, 3),
                   theta[nf + 3 * K:].copy())


def force_slice(n_transitions: int) -> slice:
    """Where the forces live in θ."""
    return slice(0, n_transitions * K * 3)


def contact_slice(n_transitions: int) -> slice:
    nf = n_transitions * K * 3
    return slice(nf, nf + 3 * K)


def velocity_slice(n_transitions: int) -> slice:
    nf = n_transitions * K * 3
    return slice(nf + 3 * K, nf + 3 * K + 6)


@dataclass(frozen=True)
class VariableLayout:
    """The map θ(x) and its Jacobian (see the module docstring).

    Attributes:
        force_param: a force parameterisation of :mod:`forceopt.fit.cone` (m variables per finger per
            frame; its normals fix T−1).
        contacts0: (K, 3) reference contact points, object frame, m.
        contact_tangents: (K, 3, 2) object-frame tangent basis at contacts0, or None (contacts fixed).
        velocity0: (6,) initial velocity used when it is not fitted (and as the reference when it is).
        fit_velocity: the initial velocity is a decision variable.
    """

    force_param: object
    contacts0: np.ndarray
    contact_tangents: np.ndarray | None
    velocity0: np.ndarray
    fit_velocity: bool

    @property
    def n_transitions(self) -> int:
        return self.force_param.normals.shape[0]

    @property
    def n_weights(self) -> int:
        """Force variables per finger per frame."""
        return self.force_param.n_vars

    @property
    def n_force_vars(self) -> int:
        return self.n_transitions * K * self.n_weights

    @property
    def n_contact_vars(self) -> int:
        return 0 if self.contact_tangents is None else 2 * K

    @property
    def size(self) -> int:
        return self.n_force_vars + self.n_contact_vars + (6 if self.fit_velocity else 0)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x -> (force variables (T−1, K, m), contact offsets (K, 2) or (0,), velocity (6,) or (0,))."""
        nf, nc = self.n_force_vars, self.n_contact_vars
        w = x[:nf].reshape(self.n_transitions, K, self.n_weights)
        u = x[nf:nf + nc].reshape(K, 2) if nc else x[nf:nf]
        return w, u, x[nf + nc:]

    def params(self, x: np.ndarray) -> PhysicalParams:
        """θ(x)."""
        w, u, vel = self.split(np.asarray(x, float))
        forces = self.force_param.forces(w)
        contacts = self.contacts0 if self.contact_tangents is None else (
            self.contacts0 + np.einsum("kij,kj->ki", self.contact_tangents, u))
        return PhysicalParams(forces, contacts, vel.copy() if self.fit_velocity else self.velocity0.copy())

    def d_params(self, x: np.ndarray) -> np.ndarray:
        """(n_θ, n_x) dθ/dx at x (block-diagonal per finger and frame for the forces)."""
        T1, m = self.n_transitions, self.n_weights
        w, _, _ = self.split(np.asarray(x, float))
        dF = self.force_param.d_forces(w)  # (T−1, K, 3, m)
        A = np.zeros((PhysicalParams.size(T1), self.size))
        fs = force_slice(T1)
        for t in range(T1):
            for k in range(K):
                r0, c0 = (t * K + k) * 3, (t * K + k) * m
                A[fs.start + r0:fs.start + r0 + 3, c0:c0 + m] = dF[t, k]
        col = self.n_force_vars
        if self.contact_tangents is not None:
            cs = contact_slice(T1)
            for k in range(K):
                A[cs.start + 3 * k:cs.start + 3 * k + 3, col + 2 * k:col + 2 * k + 2] = self.contact_tangents[k]
            col += 2 * K
        if self.fit_velocity:
            A[velocity_slice(T1), col:col + 6] = np.eye(6)
        return A

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lb, ub) of x: pyramid weights ≥ 0, everything else free."""
        lb = np.full(self.size, -np.inf)
        if self.force_param.nonnegative:
            lb[:self.n_force_vars] = 0.0
        return lb, np.full(self.size, np.inf)

    def x_from(self, forces: np.ndarray, velocity0: np.ndarray | None = None) -> np.ndarray:
        """A decision vector whose forces are (close to) ``forces`` (T−1, K, 3), contacts at c0 and
        the velocity ``velocity0`` (default: the layout's)."""
        check_shape("forces", forces, (self.n_transitions, K, 3))
        parts = [self.force_param.from_forces(forces).ravel(), np.zeros(self.n_contact_vars)]
        if self.fit_velocity:
            parts.append(self.velocity0 if velocity0 is None else np.asarray(velocity0, float))
        return np.concatenate(parts)
