"""Baselines in the same table as the model (issue 9 §5), each as (contacts, forces) for a batch that
then goes through the same simulation and metrics:

- ``zero_force``: no hand at all; the object falls under gravity from its initial state.
- ``static_hold``: at every frame, the wrench that holds the object still against gravity (F = −m g,
  τ = 0) at its current simulated pose, split over the true contacts (their mesh normals) by
  :func:`learn.split.split_wrench` (the friction-cone SOCP of forceopt.wrench: minimum norm, every
  finger pushing). Re-solved per frame (closed loop) because forces held in the world frame while the
  lever arms turn add a torque that spins a squeezed object up within a clip. The model's default
  ``wrench`` head is this baseline plus a learned residual, by the same code.
- ``pseudo_label``: replays the pseudo-label forces (``forceopt fit``'s output) at the true contacts.
- ``mean_cp``: the training split's mean contact points per object (contact-point error only).
"""

from __future__ import annotations

import numpy as np
import torch

from forceopt.geometry.rotations import unitquat_to_rotmat
from learn.data import ClipBatch, ObjectTable
from learn.model import static_hold_wrench
from learn.split import Split, split_wrench

BASELINES = ("zero_force", "static_hold", "pseudo_label", "mean_cp")


def zero_force(batch: ClipBatch) -> torch.Tensor:
    """(B, T-1, K, 3) zeros, N."""
    b, t = batch.keypoints_px.shape[:2]
    return torch.zeros(b, t - 1, 5, 3, dtype=torch.float64)


def static_hold_forces(state: torch.Tensor, batch: ClipBatch, sim, mu: float = 0.8, warm=None) -> Split:
    """Per clip the cone-respecting minimum-norm forces (B, K, 3) N world at the true contacts, at the pose
    of ``state`` (B, 13), that cancel gravity with zero torque (``warm``: the previous frame's dual)."""
    o = batch.object_index
    R = unitquat_to_rotmat(state[:, 3:7].detach()).transpose(-1, -2)
    return split_wrench(static_hold_wrench(sim, o), batch.contacts @ R, batch.contact_normals @ R, mu,
                        sim.weight[o], sim.objects.radius[o], warm)


def static_hold(batch: ClipBatch, objects: ObjectTable, sim) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Closed-loop static hold through the simulator layer: (forces (B, T-1, K, 3) N, states (B, T, 13), ok (B,))."""
    state, states, forces = batch.state0, [batch.state0], []
    ok = torch.ones(len(batch), dtype=torch.bool)
    dual = None
    for _ in range(batch.keypoints_px.shape[1] - 1):
        split = static_hold_forces(state, batch, sim, warm=dual)
        f, dual = split.forces, split.dual
        state, ok_t = sim.step(batch.object_index, state, f, batch.contacts)
        ok &= ok_t
        forces.append(f)
        states.append(state)
    return torch.stack(forces, 1), torch.stack(states, 1), ok


def mean_contacts(train_contacts: dict[str, np.ndarray], batch: ClipBatch, objects: ObjectTable) -> torch.Tensor:
    """(B, K, 3) m: the mean training contacts of each clip's object (``train_contacts``: name -> (K, 3))."""
    return torch.tensor(np.stack([train_contacts[objects.names[int(o)]] for o in batch.object_index]),
                        dtype=torch.float64)


def train_mean_contacts(dataset) -> dict[str, np.ndarray]:
    """name -> (K, 3) mean contact points over the dataset's clips (one per recording, not per clip)."""
    per: dict[str, list] = {}
    seen = set()
    for s in dataset.sequences:
        key = (s.object.name, s.meta["clip_ind"])
        if key not in seen:
            seen.add(key)
            per.setdefault(s.object.name, []).append(s.contacts)
    return {k: np.mean(v, axis=0) for k, v in per.items()}
