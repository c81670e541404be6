"""``BodyBatch``: the physical parameters of B simulated bodies, one value for a whole batch.

A batch may mix objects (a training batch holds clips of different objects); every per-sample
quantity is a tensor with a leading B dim, every per-batch one a Python scalar. It is built in one
place, :meth:`BodyBatch.from_objects`, from the objects and a :class:`SimConfig` through
:func:`forceopt.sim.params.resolve_dynamics` (so the SI default and the authors' compatibility
conventions are decided once), and moves with ``.to(device, dtype)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch

from forceopt.errors import ForceoptError
from forceopt.sim.base import SimConfig
from forceopt.sim.params import Dynamics, resolve_dynamics


@dataclass(frozen=True, eq=False)
class BodyBatch:
    """B bodies under one :class:`SimConfig`.

    Attributes:
        mass: (B,) kg (compat mass override applied).
        inertia, inertia_inv: (B, 3, 3) body-frame inertia about the COM and its inverse, kg·m².
        gravity: (B, 3) m/s², world frame.
        keypoints: (B, N, 3) object-frame keypoints, m (N = 10).
        dt: substep, s.  substeps: per video frame.  force_substeps: how many of a frame's first
            substeps carry its force (all: zero-order hold; 1: the authors' impulse).
        force_scale: factor on every force (compat multiplier, else 1).  damping: Bullet's c (0 in SI).
        force_frame: "world" or "body" (see :class:`SimConfig`).
        objects: the B RigidObjects (the PyBullet backend builds its bodies from them).
        config: the SimConfig the batch was built from.
    """

    mass: torch.Tensor
    inertia: torch.Tensor
    inertia_inv: torch.Tensor
    gravity: torch.Tensor
    keypoints: torch.Tensor
    dt: float
    substeps: int
    force_substeps: int
    force_scale: float
    damping: float
    force_frame: str
    objects: tuple
    config: SimConfig

    @classmethod
    def from_objects(cls, objects: Sequence, config: SimConfig, device=None,
                     dtype: torch.dtype = torch.float64) -> BodyBatch:
        """Bodies of ``objects`` (B RigidObjects; repeats and mixtures allowed) under ``config``."""
        if not isinstance(config, SimConfig):
            raise ForceoptError(f"config: expected a SimConfig, got {type(config).__name__}")
        objects = tuple(objects)
        if not objects:
            raise ForceoptError("objects: expected at least one object")
        cache: dict[int, Dynamics] = {}
        dyns = [cache.setdefault(id(o), resolve_dynamics(o, config)) for o in objects]
        kp = [np.asarray(o.keypoints, float) for o in objects]
        if len({k.shape for k in kp}) != 1:
            raise ForceoptError(f"objects: keypoint arrays differ in shape ({sorted({k.shape for k in kp})})")
        d0 = dyns[0]

        def t(x):
            return torch.as_tensor(np.asarray(x, float), dtype=dtype, device=device)

        inertia = np.stack([d.inertia for d in dyns])
        return cls(mass=t([d.mass for d in dyns]), inertia=t(inertia), inertia_inv=t(np.linalg.inv(inertia)),
                   gravity=t(np.stack([d.gravity for d in dyns])), keypoints=t(np.stack(kp)),
                   dt=d0.dt, substeps=d0.substeps, force_substeps=d0.force_substeps,
                   force_scale=d0.force_scale, damping=d0.damping, force_frame=config.force_frame,
                   objects=objects, config=config)

    def __len__(self) -> int:
        return int(self.mass.shape[0])

    @property
    def device(self) -> torch.device:
        return self.mass.device

    @property
    def dtype(self) -> torch.dtype:
        return self.mass.dtype

    def to(self, device=None, dtype: torch.dtype | None = None) -> BodyBatch:
        """The same bodies with every tensor on ``device`` / in ``dtype`` (self when nothing changes)."""
        dev = self.device if device is None else torch.device(device)
        dt = self.dtype if dtype is None else dtype
        if dev == self.device and dt == self.dtype:
            return self
        kw = {k: getattr(self, k).to(device=dev, dtype=dt)
              for k in ("mass", "inertia", "inertia_inv", "gravity", "keypoints")}
        return replace(self, **kw)

    def __getitem__(self, idx) -> BodyBatch:
        """Sub-batch by index tensor, integer array, list, slice or int (an int keeps the batch dim)."""
        n = len(self)
        if isinstance(idx, slice):
            rows = np.arange(n)[idx]
        elif isinstance(idx, (int, np.integer)):
            rows = np.array([int(idx)])
        else:
            rows = np.asarray(idx.detach().cpu() if isinstance(idx, torch.Tensor) else idx)
            if rows.dtype == bool:
                rows = np.flatnonzero(rows)
            rows = rows.astype(np.int64).ravel()
        if rows.size and (rows.min() < -n or rows.max() >= n):
            raise ForceoptError(f"bodies: index out of range for a batch of {n}")
        rows = rows % n if rows.size else rows
        sel = torch.as_tensor(rows, device=self.device)
        kw = {k: getattr(self, k).index_select(0, sel)
              for k in ("mass", "inertia", "inertia_inv", "gravity", "keypoints")}
        return replace(self, objects=tuple(self.objects[i] for i in rows.tolist()), **kw)

    def repeat_interleave(self, repeats: int) -> BodyBatch:
        """Each body ``repeats`` times in a row (B·repeats bodies), e.g. one per perturbation."""
        return self[np.repeat(np.arange(len(self)), repeats)]

    def dynamics(self, i: int) -> Dynamics:
        """Sample ``i`` as float64 numpy :class:`Dynamics` (what the numpy backends integrate)."""
        mass, inertia, _, gravity = self.numpy_params()
        return Dynamics(float(mass[i]), inertia[i], gravity[i], self.dt, self.substeps,
                        self.force_substeps, self.force_scale, self.damping)

    def numpy_params(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(mass (B,), inertia (B, 3, 3), inertia_inv (B, 3, 3), gravity (B, 3)) as float64 numpy
        (read-only; computed once per batch — the numpy backends ask for them on every call)."""
        cached = self.__dict__.get("_numpy_params")
        if cached is None:
            cached = tuple(getattr(self, k).detach().cpu().double().numpy()
                           for k in ("mass", "inertia", "inertia_inv", "gravity"))
            for a in cached:
                a.flags.writeable = False
            object.__setattr__(self, "_numpy_params", cached)
        return cached


def as_bodies(bodies_or_obj, config: SimConfig | None, batch: int) -> BodyBatch:
    """``bodies_or_obj`` as a BodyBatch of ``batch`` samples (one object is repeated ``batch`` times)."""
    if isinstance(bodies_or_obj, BodyBatch):
        if len(bodies_or_obj) != batch:
            raise ForceoptError(f"bodies: expected {batch} bodies (one per sample), got {len(bodies_or_obj)}")
        return bodies_or_obj
    if config is None:
        raise ForceoptError("config: a SimConfig is needed to simulate an object")
    return BodyBatch.from_objects([bodies_or_obj] * batch, config)


def refuse_grad(**named) -> None:
    """Raise if any input is a tensor that requires grad: a numpy path would silently drop it."""
    for name, x in named.items():
        if isinstance(x, torch.Tensor) and x.requires_grad:
            raise ForceoptError(f"{name}: requires grad, but this path computes in numpy and would drop "
                                "the gradient; use the torch backend's rollout or DifferentiableStep")


class ObjectCalls:
    """Single-object numpy conveniences every backend shares (built on its ``rollout``/``step_frames``).

    Inputs are validated (shapes, finiteness, unit quaternions; one-line errors), computed in float64,
    and a blown-up result raises naming the frame. Tensors that require grad are refused.
    """

    def _object_bodies(self, obj, config: SimConfig) -> BodyBatch:
        """A one-body batch of ``obj``, cached for the last few (object, config) pairs: building one
        costs ~50-100 µs, as much as a PyBullet frame, and the fit asks for the same one per frame."""
        if not isinstance(config, SimConfig):
            raise ForceoptError(f"config: expected a SimConfig, got {type(config).__name__}")
        cache = self.__dict__.setdefault("_bodies_cache", {})
        key = (id(obj), config)
        hit = cache.get(key)
        if hit is not None and hit.objects[0] is obj:
            return hit
        if len(cache) >= 8:
            cache.pop(next(iter(cache)))
        cache[key] = bodies = BodyBatch.from_objects([obj], config)
        return bodies

    def rollout_object(self, obj, state0, forces, contacts, config: SimConfig) -> np.ndarray:
        """States (T+1, 13) of ``obj`` from state0 (13,), forces (T, K, 3) N world, contacts (K, 3) m
        object frame, float64 numpy."""
        from forceopt.sim.validate import check_rollout_inputs, check_states_finite

        refuse_grad(state0=state0, forces=forces, contacts=contacts)
        s, f, c = check_rollout_inputs(state0, forces, contacts)
        bodies = self._object_bodies(obj, config)
        with torch.no_grad():
            states = self.rollout(bodies, s[None], f[None], c[None]).states[0]
        states = _to_numpy(states)
        check_states_finite(states)
        return states

    def step_frames_object(self, obj, states, forces, contacts, config: SimConfig) -> np.ndarray:
        """N independent one-frame steps of ``obj``: states (N, 13), forces (N, K, 3), contacts
        (N, K, 3) or (K, 3) -> (N, 13) float64 numpy."""
        from forceopt.sim.validate import check_frame_batch, check_states_finite

        refuse_grad(states=states, forces=forces, contacts=contacts)
        s, f, c = check_frame_batch(states, forces, contacts)
        bodies = self._object_bodies(obj, config).repeat_interleave(len(s))
        with torch.no_grad():
            out = _to_numpy(self.step_frames(bodies, s, f, c))
        check_states_finite(out, "step_frames", chained=False)
        return out

    def substep_states_object(self, obj, states, forces, contacts, config: SimConfig) -> np.ndarray:
        """(T−1, n, 13) the state at the start of every substep of every frame of ``obj``, each frame
        started from ``states[t]`` (T, 13) under ``forces[t]`` (T−1, K, 3), contacts (K, 3)."""
        from forceopt.sim.validate import check_frame_batch

        s = np.asarray(states, float)[:-1]
        refuse_grad(states=states, forces=forces, contacts=contacts)
        s, f, c = check_frame_batch(s, forces, contacts)
        bodies = BodyBatch.from_objects([obj], config).repeat_interleave(len(s))
        with torch.no_grad():
            sub = self.rollout(bodies, s, f[:, None], c, substeps=True).substates
        return _to_numpy(sub)[:, 0]

    def step_frame_object(self, obj, state, forces, contacts, config: SimConfig) -> np.ndarray:
        """Next state (13,) after one video frame from state (13,), forces (K, 3), contacts (K, 3)."""
        return self.rollout_object(obj, state, np.asarray(forces, float)[None], contacts, config)[1]


def _to_numpy(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().double().numpy()
    return np.asarray(x, float)
