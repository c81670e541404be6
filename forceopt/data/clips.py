"""Cutting recordings into fixed-length clips, and the initial state of a clip.

The rule (documented, and the same for real and synthetic data):

1. A split's *timeline* of an object is every time listed for that object in
   ``{split}_time_to_clip_ind.json``, sorted chronologically (all clip indices together).
2. Each time in ``{split}_cleaned_start_states.json`` starts one candidate clip per object whose
   timeline holds it: the L consecutive times of that timeline beginning there.
3. A candidate with fewer than L times left in the timeline is dropped (it runs off the end), and so
   is one with a frame that has no pose annotation (the authors' loader never formed such windows:
   it walked the pose file's timeline).
4. A candidate whose L times belong to more than one clip index is an error naming the start time and
   the two indices (``skip_spanning=True`` drops it instead — what the authors' loader did silently).
5. A start time that no object's timeline of that split holds is dropped.

The authors' loader (touchTorch ``get_possible_object_sequences``) walked the object's pose timeline
instead and also required the start in the start-state list and a single clip index; on files written
by :func:`~forceopt.data.datasetforce_write.write_dataset` the two rules give the same clips. Unlike
their loader we add no time-reversed copies (that was training augmentation, not data).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Container
from dataclasses import dataclass

import numpy as np

from forceopt.errors import ForceoptError
from forceopt.geometry.rotations import quat_conjugate, quat_multiply, unitquat_to_rotvec
from forceopt.sim.base import STATE_DIM, SimConfig


@dataclass(frozen=True)
class TimelineEntry:
    """One annotated frame of an object in a split."""

    time: _dt.datetime
    key: str       # the time string exactly as in the files
    clip_ind: int


@dataclass(frozen=True)
class ClipWindow:
    """A clip: ``length`` frames of recording (object_name, clip_ind) starting at frame ``start``
    (index within the recording)."""

    object_name: str
    clip_ind: int
    split: str
    start: int
    length: int

    @property
    def id(self) -> str:
        """Stable, shell-friendly id, e.g. ``standin_048_hammer-c012-t0153``."""
        return f"{self.object_name}-c{self.clip_ind:03d}-t{self.start:04d}"


def cut_clips(object_name: str, split: str, timeline: list[TimelineEntry], start_keys: list[str],
              length: int, skip_spanning: bool = False, where: str = "",
              posed: Container[str] | None = None, dropped: list[str] | None = None) -> list[ClipWindow]:
    """The clips of one object in one split, by the rule in the module docstring, in time order.

    ``dropped``: with ``skip_spanning``, the start keys of the windows dropped for spanning two clip
    indices are appended to it (the reader counts them).

    Args:
        timeline: the object's frames in this split, any order (sorted here).
        start_keys: the split's allowed start times (strings as in the files).
        length: L, frames per clip (>= 2).
        where: the file named in the spanning error.
        posed: the times that have a pose annotation (None: all).
    """
    if length < 2:
        raise ForceoptError(f"clip_length: must be at least 2, got {length}")
    line = sorted(timeline, key=lambda e: e.time)
    pos = {e.key: i for i, e in enumerate(line)}
    frame_in_recording: dict[str, int] = {}
    counts: dict[int, int] = {}
    for e in line:
        frame_in_recording[e.key] = counts.get(e.clip_ind, 0)
        counts[e.clip_ind] = frame_in_recording[e.key] + 1
    clips = []
    for key in sorted(set(start_keys) & set(pos), key=lambda k: line[pos[k]].time):
        j = pos[key]
        if j + length > len(line):
            continue
        window = line[j:j + length]
        if posed is not None and not all(e.key in posed for e in window):
            continue
        other = next((e.clip_ind for e in window if e.clip_ind != window[0].clip_ind), None)
        if other is not None:
            if skip_spanning:
                if dropped is not None:
                    dropped.append(key)
                continue
            raise ForceoptError(
                f"{where}: the {length}-frame clip of {object_name} starting at {key} spans clip indices "
                f"{window[0].clip_ind} and {other}")
        clips.append(ClipWindow(object_name, window[0].clip_ind, split, frame_in_recording[key], length))
    return clips


OMEGA_MAX = 50.0  # rad/s: no hand spins a held object faster (8 rev/s); beyond, the estimate is noise
SPEED_MAX = 5.0  # m/s: likewise for the COM


def _velocity(d: np.ndarray, order: int, n: int, fps: int) -> np.ndarray:
    """v0 (3,) from per-frame displacements d (M, 3) under the integrator (module docs of
    :func:`state0_from_poses`): order 0 constant velocity, 1 constant force, 2 linearly varying force."""
    delta = 1.0 / fps
    c = (n + 1) / (2 * n)
    rows = []
    for j in range(d.shape[0]):
        # d_j = Δ·v0 + Δ²·(Σ_{i<j} a_i + c·a_j) with a_i = a + i·b
        rows.append([delta, delta ** 2 * (j + c), delta ** 2 * (j * (j - 1) / 2 + c * j)][:order + 1])
    A = np.asarray(rows)
    sol, *_ = np.linalg.lstsq(A, d, rcond=None)
    return sol[0]


def state0_from_poses(poses: np.ndarray, fps: int, substeps: int | None = None) -> np.ndarray:
    """Initial state (13,) [p, q xyzw, v, ω] from the first annotated poses (2+, 7), world frame.

    The velocities are *exact for the integrator* (DESIGN.md §4) under a per-frame force that varies
    linearly over the first frames: with n substeps of dt per frame (Δ = n·dt) and acceleration a_j
    held over frame j, semi-implicit Euler moves frame j by d_j = Δ·v_j + c·Δ²·a_j with
    v_j = v0 + Δ·Σ_{i<j} a_i and c = (n + 1)/(2n). With a_j = a + j·b, four poses (three
    displacements) determine v0, a, b; three poses give the constant-force solution
    v0 = [(p1 − p0) − (p2 − 2·p1 + p0)·c] / Δ; two, the first-order difference (off by about a·Δ/2).
    More poses: least squares over the linear-force model.

    The same is applied to the world-frame rotation vectors r_k = rotvec(q_k ⊗ q0⁻¹) (exact for an
    angular acceleration about a fixed axis, a good estimate otherwise). Robustness: higher orders
    amplify pose noise, so an estimate faster than OMEGA_MAX rad/s or SPEED_MAX m/s (no hand moves a
    held object so) falls back to the next lower order, down to first order, and is then clipped to
    that bound — an absurd initial spin would otherwise send the simulated object off.

    Args:
        poses: (N ≥ 2, 7) [p COM, q xyzw], world frame.
        fps: video frames per second.
        substeps: simulation substeps per frame (default: the simulator's, 240 Hz / fps).
    """
    n = SimConfig(fps=fps).substeps if substeps is None else int(substeps)
    poses = np.asarray(poses, float)
    p0, q0 = poses[0, :3], poses[0, 3:7]
    r = np.array([np.zeros(3)] + [np.asarray(unitquat_to_rotvec(quat_multiply(q, quat_conjugate(q0))), float)
                                  for q in poses[1:, 3:7]])
    dp = np.diff(poses[:, :3], axis=0)
    dr = np.diff(r, axis=0)
    v = w = None
    for order in range(min(2, dp.shape[0] - 1), -1, -1):
        v = _velocity(dp[:order + 1] if order < 2 else dp, order, n, fps)
        w = _velocity(dr[:order + 1] if order < 2 else dr, order, n, fps)
        if np.linalg.norm(v) <= SPEED_MAX and np.linalg.norm(w) <= OMEGA_MAX:
            break
    v = v * min(1.0, SPEED_MAX / max(np.linalg.norm(v), 1e-300))
    w = w * min(1.0, OMEGA_MAX / max(np.linalg.norm(w), 1e-300))
    state = np.concatenate([p0, q0, v, w])
    assert state.shape == (STATE_DIM,)
    return state
