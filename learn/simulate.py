"""The ONE module of ``learn`` that calls the simulator: the differentiable one-frame step over a
mixed-object batch, and no-gradient rollouts for baselines and evaluation.

Written against the dynamics-layer contract (``forceopt.sim``: ``BodyBatch``, ``DifferentiableStep``
with ``grad = exact | central | authors``, ``FDSteps``). The bodies of the object table are built once;
a batch's bodies are that ``BodyBatch`` indexed by the batch's ``object_index``, so a batch may mix
objects and the simulator runs it in one call.

Non-finite handling: a sample whose inputs (state, forces, contacts) or output state are not finite is
excluded from the simulator call (so no NaN enters the graph), is parked at a finite placeholder state
and is flagged ``ok = False``; the loss drops it and the trainer counts it.
"""

from __future__ import annotations

import torch

from forceopt.sim import BodyBatch, DifferentiableStep, FDSteps, SimConfig
from forceopt.sim.differentiable import JacobianStep
from forceopt.sim.fd_workers import FDWorkers
from learn.config import SimLayerConfig
from learn.data import ClipDataset, ObjectTable


def parked_state(like: torch.Tensor) -> torch.Tensor:
    """(B, 13) a finite placeholder (1 m in front of the camera, identity, at rest) for dropped samples, so
    that nothing non-finite reaches the network or autograd."""
    s = torch.zeros_like(like)
    s[:, 2] = 1.0
    s[:, 6] = 1.0
    return s


def sanitize_state(state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(state with non-finite rows replaced by :func:`parked_state`, ok (B,) bool)."""
    ok = torch.isfinite(state).all(-1)
    return torch.where(ok[:, None], state, parked_state(state.detach())), ok


class SimLayer:
    """The simulator in the loop for batches over an :class:`ObjectTable`.

    Args:
        config: gradient scheme, FD backend and FD steps (SI: state entries, N, m).
        objects: the object table the batches' ``object_index`` points into.
        sim_config: the dataset's SimConfig (fps, substeps, gravity, compat, force frame): the
            simulator must integrate the frame the data was made with; :meth:`for_dataset` takes it
            from the dataset.
        seed: seed of the authors' random FD signs.
    Attributes:
        weight: (O,) N, m·|g| of every object as simulated (the force unit of the network's outputs).
    """

    def __init__(self, config: SimLayerConfig, objects: ObjectTable, sim_config: SimConfig, seed: int = 0):
        self.config = config
        self.objects = objects
        self.sim_config = sim_config
        self.bodies = BodyBatch.from_objects(objects.objects, sim_config)
        self.generator = torch.Generator().manual_seed(seed)
        fd = FDSteps(state=config.h_state, force=config.h_force, contact=config.h_contact)
        self._grad_step = DifferentiableStep(grad=config.grad, backend=None if config.grad == "exact" else
                                             config.fd_backend, fd_steps=fd, generator=self.generator)
        # Without a gradient every scheme takes the same step; the torch backend is the fastest.
        self._plain_step = DifferentiableStep(grad="exact")
        self.weight = self.bodies.mass * self.bodies.gravity.norm(dim=-1)
        self._fd_steps = fd
        self._fd_workers: FDWorkers | None = None  # started on the first gradient step that needs them

    @classmethod
    def for_dataset(cls, config: SimLayerConfig, dataset: ClipDataset, seed: int = 0) -> SimLayer:
        """The layer for ``dataset``'s clips: its object table and the simulation settings its reader
        reports (:attr:`forceopt.data.datasetforce.DatasetForce.sim_config`: the generator's force
        frame for synthetic data, "body" by default; "world" for data that records none, such as the
        authors' release)."""
        return cls(config, dataset.objects, dataset.reader.sim_config, seed=seed)

    @property
    def fd_workers(self) -> FDWorkers | None:
        """The worker processes of ``central`` FD-PyBullet (``config.fd_workers`` > 0), else None."""
        if self.config.fd_workers > 0 and self._fd_workers is None:
            self._fd_workers = FDWorkers(self.objects.objects, self.sim_config, self._fd_steps,
                                         self.config.fd_workers)
        return self._fd_workers

    def _call(self, rows, state, forces, contacts, grad: bool):
        if grad and self.config.fd_workers > 0:
            index, workers = rows.numpy(), self.fd_workers
            return JacobianStep.apply(state, forces, contacts, lambda s, f, c: workers.jacobians(index, s, f, c))
        fn = self._grad_step if grad else self._plain_step
        return fn(self.bodies[rows], state, forces, contacts)

    def step(self, object_index: torch.Tensor, state: torch.Tensor, forces: torch.Tensor,
             contacts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One video frame for every sample.

        Args:
            object_index: (B,) rows of the object table; state (B, 13) world SI; forces (B, K, 3) N world;
            contacts (B, K, 3) m object frame.
        Returns:
            next_state (B, 13) float64 (differentiable w.r.t. all three inputs), ok (B,) bool.
        """
        grad = torch.is_grad_enabled() and (state.requires_grad or forces.requires_grad or contacts.requires_grad)
        state, forces, contacts = state.double(), forces.double(), contacts.double()
        ok = (torch.isfinite(state).all(-1) & torch.isfinite(forces).flatten(1).all(-1)
              & torch.isfinite(contacts).flatten(1).all(-1))
        out = torch.where(ok[:, None], state.detach(), parked_state(state))
        rows = torch.nonzero(ok).flatten()
        if len(rows) == 0:
            return out, ok
        sel = object_index[rows]
        nxt = self._call(sel, state[rows], forces[rows], contacts[rows], grad)
        fin = torch.isfinite(nxt).all(-1)
        if not bool(fin.all()):  # rare: recompute without the diverging samples
            ok = ok.clone()
            ok[rows[~fin]] = False
            rows, sel = rows[fin], sel[fin]
            if len(rows) == 0:
                return out, ok
            nxt = self._call(sel, state[rows], forces[rows], contacts[rows], grad)
        return out.index_copy(0, rows, nxt), ok

    def rollout(self, object_index, state0, forces, contacts) -> tuple[torch.Tensor, torch.Tensor]:
        """Rollout under given forces (B, T, K, 3) -> states (B, T+1, 13), ok (B,); frame by frame."""
        states, ok = [state0.double()], torch.ones(len(state0), dtype=torch.bool)
        s = states[0]
        for t in range(forces.shape[1]):
            s, ok_t = self.step(object_index, s, forces[:, t], contacts)
            ok = ok & ok_t
            states.append(s)
        return torch.stack(states, 1), ok
