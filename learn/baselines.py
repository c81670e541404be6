"""Baselines in the same table as the model (issue 9 §5), each as (contacts, forces) for a batch that
then goes through the same simulation and metrics:

- ``zero_force``: no hand at all; the object falls under gravity from its initial state.
- ``static_hold``: at every frame, the wrench that holds the object still against gravity (F = −m g,
  τ = 0) at its current simulated pose, split over the true contacts by forceopt.wrench's friction-cone
  SOCP (minimum norm, every finger pushing). Re-solved per frame (closed loop) because forces held in the
  world frame while the lever arms turn add a torque that spins a squeezed object up within a clip.
- ``pseudo_label``: replays the pseudo-label forces (``forceopt fit``'s output) at the true contacts.
- ``mean_cp``: the training split's mean contact points per object (contact-point error only).
"""

from __future__ import annotations

import numpy as np
import torch

from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.objects.surface import inward_normals
from forceopt.wrench import distribute_wrench
from learn.data import ClipBatch, ObjectTable

BASELINES = ("zero_force", "static_hold", "pseudo_label", "mean_cp")


def zero_force(batch: ClipBatch) -> torch.Tensor:
    """(B, T-1, K, 3) zeros, N."""
    b, t = batch.keypoints_px.shape[:2]
    return torch.zeros(b, t - 1, 5, 3, dtype=torch.float64)


def static_hold_forces(state: torch.Tensor, batch: ClipBatch, objects: ObjectTable,
                       gravity: np.ndarray) -> torch.Tensor:
    """(B, K, 3) N world: per clip the cone-respecting minimum-norm forces at the true contacts, at the pose
    of ``state`` (B, 13), that cancel gravity with zero torque."""
    out = []
    for i in range(len(batch)):
        o = int(batch.object_index[i])
        c = batch.contacts[i].numpy()
        R = unitquat_to_rotmat(state[i, 3:7].detach().numpy())
        normals = inward_normals(objects.objects[o], c) @ R.T
        wrench = np.concatenate([-float(objects.mass[o]) * np.asarray(gravity, float), np.zeros(3)])
        out.append(distribute_wrench(wrench[None], (c @ R.T)[None], normals[None]).forces[0])
    return torch.tensor(np.stack(out), dtype=torch.float64)


def static_hold(batch: ClipBatch, objects: ObjectTable, sim) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Closed-loop static hold through the simulator layer: (forces (B, T-1, K, 3) N, states (B, T, 13), ok (B,))."""
    gravity = sim.sim_config.effective_gravity()
    state, states, forces = batch.state0, [batch.state0], []
    ok = torch.ones(len(batch), dtype=torch.bool)
    for _ in range(batch.keypoints_px.shape[1] - 1):
        f = static_hold_forces(state, batch, objects, gravity)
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
