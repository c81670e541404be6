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
from forceopt.sim.base import STATE_DIM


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
              posed: Container[str] | None = None) -> list[ClipWindow]:
    """The clips of one object in one split, by the rule in the module docstring, in time order.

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
                continue
            raise ForceoptError(
                f"{where}: the {length}-frame clip of {object_name} starting at {key} spans clip indices "
                f"{window[0].clip_ind} and {other}")
        clips.append(ClipWindow(object_name, window[0].clip_ind, split, frame_in_recording[key], length))
    return clips


def state0_from_poses(poses: np.ndarray, fps: int) -> np.ndarray:
    """Initial state (13,) [p, q xyzw, v, ω] from the first two annotated poses (2+, 7), world frame.

    v = (p1 − p0)·fps and ω = rotvec(q1 ⊗ q0⁻¹)·fps (world frame, matching the integrator's
    q ← exp(ω dt) ⊗ q): first-order finite differences over one video frame. A rough guess — the fit
    optimises the initial velocity anyway.
    """
    p0, q0 = poses[0, :3], poses[0, 3:7]
    p1, q1 = poses[1, :3], poses[1, 3:7]
    v = (p1 - p0) * fps
    w = np.asarray(unitquat_to_rotvec(quat_multiply(q1, quat_conjugate(q0))), float) * fps
    state = np.concatenate([p0, q0, v, w])
    assert state.shape == (STATE_DIM,)
    return state
