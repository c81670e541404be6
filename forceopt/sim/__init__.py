"""The one dynamics layer: rigid-body simulation of the held object, batched over mixed objects.

Read top-down:

- :mod:`~forceopt.sim.base` — :class:`SimConfig` (time, gravity, force frame, the authors'
  :class:`CompatConfig`), the :class:`Simulator` and :class:`FrameModel` protocols, :class:`Rollout`;
- :mod:`~forceopt.sim.params` / :mod:`~forceopt.sim.bodies` — the numbers a backend integrates,
  resolved once; :class:`BodyBatch`, the bodies of a batch (per-sample mass, inertia, gravity, keypoints);
- backends, chosen in exactly one place, :func:`make_simulator`:
  ``"pybullet"`` the reference (what the paper used), ``"torch"`` the exact batched differentiable
  replica (autograd), ``"casadi"`` the same integrator in CasADi symbols with exact frame Jacobians
  (the fit's model, :meth:`CasadiSimulator.frame_model`); the replicas share Bullet's integrator
  constants from :mod:`~forceopt.sim.integrator`;
- :mod:`~forceopt.sim.finite_diff` — batched central / authors' finite-difference Jacobians;
  :mod:`~forceopt.sim.fd_workers` — the same on PyBullet spread over worker processes;
- :mod:`~forceopt.sim.differentiable` — :class:`DifferentiableStep`, the torch function the fit and
  ``learn`` train through, and :class:`~forceopt.sim.differentiable.JacobianStep` for Jacobians from
  elsewhere.
"""

from forceopt.errors import ForceoptError
from forceopt.sim.base import (
    N_CONTACTS,
    STATE_DIM,
    CompatConfig,
    FrameModel,
    Rollout,
    RolloutInfo,
    SimConfig,
    Simulator,
)
from forceopt.sim.bodies import BodyBatch
from forceopt.sim.differentiable import DifferentiableStep
from forceopt.sim.finite_diff import FDSteps, FrameJacobian

SIMULATORS = ("pybullet", "torch", "casadi")


def make_simulator(name: str, **options) -> Simulator:
    """The backend called ``name`` (one of :data:`SIMULATORS`); ``options`` go to its constructor."""
    if name == "pybullet":
        from forceopt.sim.pybullet_backend import PyBulletSimulator

        return PyBulletSimulator(**options)
    if name == "torch":
        from forceopt.sim.torch_backend import TorchSimulator

        return TorchSimulator(**options)
    if name == "casadi":
        from forceopt.sim.casadi_backend import CasadiSimulator

        return CasadiSimulator(**options)
    raise ForceoptError(f"simulator: unknown name {name!r}; valid names: {', '.join(SIMULATORS)}")


__all__ = ["N_CONTACTS", "SIMULATORS", "STATE_DIM", "BodyBatch", "CompatConfig", "DifferentiableStep",
           "FDSteps", "FrameJacobian", "FrameModel", "Rollout", "RolloutInfo", "SimConfig", "Simulator", "make_simulator"]
