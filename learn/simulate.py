"""The ONE module of ``learn`` that calls the simulator: a differentiable one-frame step over a
mixed-object batch, and no-gradient rollouts for baselines and evaluation.

ADAPTER, TO BE REPLACED: the dynamics-layer contract (/work/coord/SIM_CONTRACT.md: ``BodyBatch``,
``DifferentiableStep(grad=exact|central|authors)``) is not on ``main`` yet. Until it is, this module
builds the same behaviour from today's ``forceopt.sim``: the exact gradient is the torch replica's
(``ReplicaSimulator.rollout_torch``, adjoint backward) called once per object group of the batch; the
finite-difference gradients run the PyBullet (or replica) backend's batched ``step_frames`` on every
perturbed input of every sample in one call per object group and apply the Jacobians in backward.
Only :class:`SimLayer` is used outside this module, so switching to the contract touches this file only.

Non-finite handling: a sample whose inputs (state, forces, contacts) or output state are not finite is
excluded from the simulator call (so no NaN enters the graph), keeps its previous state (detached) and is
flagged ``ok = False``; the loss drops it and the trainer counts it.
"""

from __future__ import annotations

import numpy as np
import torch

from forceopt.sim.base import STATE_DIM, SimConfig
from learn.config import SimLayerConfig
from learn.data import ObjectTable


class _FDStep(torch.autograd.Function):
    """One frame of one object for B samples; finite-difference Jacobians applied in backward.

    Inputs state (B, 13), forces (B, K, 3), contacts (B, K, 3); non-tensor args: the backend, object,
    SimConfig, scheme (central | authors), steps (h_s, h_f, h_c) and a torch.Generator (authors' signs).
    """

    @staticmethod
    def forward(ctx, state, forces, contacts, sim, obj, cfg, scheme, steps, gen):
        s = state.detach().cpu().double().numpy()
        f = forces.detach().cpu().double().numpy()
        c = contacts.detach().cpu().double().numpy()
        b, k = f.shape[:2]
        n_in = STATE_DIM + 6 * k
        x = np.concatenate([s, f.reshape(b, -1), c.reshape(b, -1)], axis=1)  # (B, n_in)
        h = np.concatenate([np.full(STATE_DIM, steps[0]), np.full(3 * k, steps[1]), np.full(3 * k, steps[2])])
        if scheme == "central":
            signs = np.concatenate([np.ones(n_in), -np.ones(n_in)])[None].repeat(b, 0)  # (B, 2n)
            cols = np.concatenate([np.arange(n_in), np.arange(n_in)])
        else:  # the authors': one-sided, a random sign per component (net_util.py)
            r = torch.rand(b, n_in, generator=gen, dtype=torch.float64).numpy()
            signs = np.where(r < 0.5, 1.0, -1.0)
            cols = np.arange(n_in)
        m = len(cols)
        pert = np.repeat(x[:, None], 1 + m, axis=1)  # (B, 1 + m, n_in)
        pert[:, 1 + np.arange(m), cols] += signs * h[cols]
        q = pert[..., 3:7]
        q /= np.linalg.norm(q, axis=-1, keepdims=True)  # renormalise after perturbation (the paper)
        flat = pert.reshape(-1, n_in)
        out = sim.step_frames(obj, flat[:, :STATE_DIM], flat[:, STATE_DIM:STATE_DIM + 3 * k].reshape(-1, k, 3),
                              flat[:, STATE_DIM + 3 * k:].reshape(-1, k, 3), cfg).reshape(b, 1 + m, STATE_DIM)
        base = out[:, 0]
        if scheme == "central":
            jac = (out[:, 1:1 + n_in] - out[:, 1 + n_in:]) / (2 * h)[None, None, :].transpose(0, 2, 1)
            jac = np.transpose(jac, (0, 2, 1))  # (B, 13, n_in)
        else:
            jac = np.transpose((out[:, 1:] - base[:, None]) / (signs * h)[..., None], (0, 2, 1))
        ctx.save_for_backward(torch.from_numpy(jac))
        ctx.k = k
        return torch.from_numpy(base).to(dtype=state.dtype, device=state.device)

    @staticmethod
    def backward(ctx, g):
        (jac,) = ctx.saved_tensors
        gin = torch.einsum("bo,boi->bi", g.detach().cpu().double(), jac).to(dtype=g.dtype, device=g.device)
        k = ctx.k
        return (gin[:, :STATE_DIM], gin[:, STATE_DIM:STATE_DIM + 3 * k].reshape(-1, k, 3),
                gin[:, STATE_DIM + 3 * k:].reshape(-1, k, 3), None, None, None, None, None, None)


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
    """The simulator in the loop for a batch over an :class:`ObjectTable`.

    Args:
        config: the gradient scheme and FD steps (forces in units of m·|g|, contacts of the radius).
        objects: the object table the batch's ``object_index`` points into.
        sim_config: the dataset's SimConfig (fps, substeps, gravity, compat).
        seed: seed of the authors' random FD signs.
    """

    def __init__(self, config: SimLayerConfig, objects: ObjectTable, sim_config: SimConfig, seed: int = 0):
        from forceopt.sim.replica import ReplicaSimulator

        self.config = config
        self.objects = objects
        self.sim_config = sim_config
        self.replica = ReplicaSimulator()
        self.fd_sim = None
        if config.grad != "exact":
            from forceopt.sim import make_simulator

            self.fd_sim = make_simulator(config.fd_backend)
        self.generator = torch.Generator().manual_seed(seed)
        g = float(np.linalg.norm(sim_config.effective_gravity()))
        self.weight = objects.mass * g  # (O,) N, the force unit of the network's outputs

    def _one_object(self, o: int, state, forces, contacts, grad: bool):
        obj = self.objects.objects[o]
        if not grad or self.config.grad == "exact":
            return self.replica.rollout_torch(obj, state, forces[:, None], contacts, self.sim_config)[:, 1]
        steps = (self.config.h_state, self.config.h_force * float(self.weight[o]),
                 self.config.h_contact * float(self.objects.radius[o]))
        return _FDStep.apply(state, forces, contacts, self.fd_sim, obj, self.sim_config, self.config.grad,
                             steps, self.generator)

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
        for o in torch.unique(object_index).tolist():
            rows = torch.nonzero((object_index == o) & ok).flatten()
            if len(rows) == 0:
                continue
            nxt = self._one_object(o, state[rows], forces[rows], contacts[rows], grad)
            fin = torch.isfinite(nxt).all(-1)
            if not bool(fin.all()):  # rare: recompute without the diverging samples
                ok = ok.clone()
                ok[rows[~fin]] = False
                rows = rows[fin]
                if len(rows) == 0:
                    continue
                nxt = self._one_object(o, state[rows], forces[rows], contacts[rows], grad)
            out = out.index_copy(0, rows, nxt)
        return out, ok

    def rollout(self, object_index, state0, forces, contacts) -> tuple[torch.Tensor, torch.Tensor]:
        """Open-loop rollout, forces (B, T, K, 3) -> states (B, T+1, 13), ok (B,); frame by frame."""
        states, ok = [state0.double()], torch.ones(len(state0), dtype=torch.bool)
        s = states[0]
        for t in range(forces.shape[1]):
            s, ok_t = self.step(object_index, s, forces[:, t], contacts)
            ok = ok & ok_t
            states.append(s)
        return torch.stack(states, 1), ok
