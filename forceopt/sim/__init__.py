"""Rigid-body simulation of the held object: one interface, several backends.

Choose a backend in exactly one place, :func:`make_simulator`:

- ``"pybullet"`` — the reference (what the paper used): :class:`PyBulletSimulator`;
- ``"replica"`` — the exact batched differentiable torch replica: :class:`ReplicaSimulator`.

Both implement :class:`Simulator` (``rollout``) plus ``step_frame``/``step_frames``, which the
finite-difference Jacobians of :mod:`forceopt.sim.finite_diff` use.
"""

from forceopt.errors import ForceoptError
from forceopt.sim.base import N_CONTACTS, STATE_DIM, CompatConfig, SimConfig, Simulator

SIMULATORS = ("pybullet", "replica")


def make_simulator(name: str) -> Simulator:
    """The backend called ``name`` (one of :data:`SIMULATORS`)."""
    if name == "pybullet":
        from forceopt.sim.pybullet_backend import PyBulletSimulator

        return PyBulletSimulator()
    if name == "replica":
        from forceopt.sim.replica import ReplicaSimulator

        return ReplicaSimulator()
    raise ForceoptError(f"simulator: unknown name {name!r}; valid names: {', '.join(SIMULATORS)}")


__all__ = ["N_CONTACTS", "SIMULATORS", "STATE_DIM", "CompatConfig", "SimConfig", "Simulator",
           "make_simulator"]
