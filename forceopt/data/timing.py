"""Time stamps are data: the checks that a recording's frames are as evenly spaced as the simulator
assumes.

Every simulator backend and the fit step a clip at one fixed interval, ``1/fps`` (8 substeps of 240 Hz at
30 fps). A clip whose time stamps say otherwise — a dropped frame (an interval of 2×, a 2-frame gap
would be 16 substeps), a duplicate time stamp (0 s), an uneven interval — is refused, not fitted as if
evenly spaced (issue 23: across a dropped frame the per-transition net-force error was 5–11 %, against
2–5 % elsewhere, with verdict ``ok``). The rules, per recording (one ``clip_ind`` of one object), on the
intervals between consecutive time stamps, exact to the microsecond:

1. **Rate.** The median interval must be within :data:`FPS_TOLERANCE` (±0.5 %) of ``1/fps`` of the
   annotation files, else the dataset is refused when it is opened (wrong files, or a wrong ``--fps``).
   Why 0.5 %: a rate off by δ scales the simulated accelerations by about 1 − 2δ; on the demo data the
   motion's part of the net force (|a| / |a − g|) is 18 % at the median and 52 % at the 90th percentile
   of frames, so δ = 0.5 % moves the net force by ≈ 0.2 % (median) to 0.5 % (90th percentile), within
   the clean-data bar of 0.5 %. The old ±25 % let 25–38 fps pass as 30. 29.97 fps (NTSC) is 0.1 % from
   30 and passes.
2. **Uneven.** An interval more than :data:`UNEVEN_TOLERANCE` (±10 %) away from the recording's median
   makes every clip containing it unusable: ``DatasetForce.load`` refuses such a clip with one line that
   names the recording, the time stamp and frame index, the interval against the median, what it looks
   like (duplicate, dropped frames, uneven) and an evenly spaced clip of the same recording to fit
   instead. Clips of the recording that do not contain it load as before. Why 10 %: if one frame were
   really captured 10 % of an interval off its slot, the fit would see a displacement error of 0.1·Δt·v,
   an acceleration error of about 2·0.1·v/Δt — 1.1 m/s² (11 % of the net force) at the demo data's
   median speed of 0.18 m/s — the size of the dropped frame's harm; smaller deviations are more likely
   noise in when the stamp was taken than in when the frame was.
3. **Jitter.** Intervals within ±10 % but more than :data:`JITTER_TOLERANCE` (1 %) away from the median
   are jitter: the clip is fitted as evenly spaced, and the commands say so on stderr (one line per
   dataset, or per sequence for single-sequence commands). Time stamps written at the microsecond from
   an exact rate (``timestamps_at_fps``, the synthetic data) deviate by at most 0.006 %.

The simulator has no per-transition interval (simulating real intervals would need a per-transition
substep count through every backend and the fit); refusing is the choice until it has one.
"""

from __future__ import annotations

import datetime as _dt
import itertools
from collections.abc import Sequence as _Seq
from dataclasses import dataclass

import numpy as np

from forceopt.errors import ForceoptError

FPS_TOLERANCE = 0.005    # relative: the median interval vs 1/fps (rule 1)
UNEVEN_TOLERANCE = 0.10  # relative: an interval vs the median beyond which its clips are refused (rule 2)
JITTER_TOLERANCE = 0.01  # relative: an interval vs the median beyond which it is reported as jitter (rule 3)
_US = _dt.timedelta(microseconds=1)


@dataclass(frozen=True)
class OddInterval:
    """An interval outside ±UNEVEN_TOLERANCE of the median: the one ending at ``frame`` (index in the
    recording; the interval is between frames ``frame - 1`` and ``frame``)."""

    frame: int
    key: str          # the time stamp of ``frame``, as in the files
    previous: str     # the time stamp of ``frame - 1``
    interval_s: float
    ratio: float      # interval / median

    @property
    def kind(self) -> str:
        """duplicate time stamp | N dropped frame(s) | uneven interval."""
        if self.interval_s <= 0:
            return "a duplicate time stamp"
        k = round(self.ratio)
        if k >= 2 and abs(self.ratio / k - 1.0) <= UNEVEN_TOLERANCE:
            return f"{k - 1} dropped frame{'s' if k > 2 else ''}"
        return "an uneven interval"


@dataclass(frozen=True)
class RecordingTiming:
    """The intervals of one recording (N frames, N-1 intervals)."""

    n_frames: int
    median_s: float
    deviation: np.ndarray            # (N-1,) |interval / median - 1|
    odd: tuple[OddInterval, ...]     # the intervals beyond UNEVEN_TOLERANCE, in time order

    def odd_in(self, start: int, end: int) -> list[OddInterval]:
        """The odd intervals inside frames [start, end) (between two of those frames)."""
        return [o for o in self.odd if start < o.frame < end]

    def jitter_in(self, start: int, end: int) -> float:
        """The largest deviation of an interval inside frames [start, end), 0 for one frame."""
        d = self.deviation[start:max(start, end - 1)]
        return float(d.max()) if d.size else 0.0

    def even_runs(self) -> list[tuple[int, int]]:
        """The evenly spaced runs of frames as [first, last] index pairs (split at each odd interval)."""
        cuts = [0] + [o.frame for o in self.odd] + [self.n_frames]
        return [(a, b - 1) for a, b in itertools.pairwise(cuts)]


def recording_timing(times: _Seq[_dt.datetime], keys: _Seq[str]) -> RecordingTiming:
    """The intervals of a recording's chronologically sorted time stamps (``keys``: the same as in the
    files, for messages)."""
    us = np.array([(b - a) // _US for a, b in itertools.pairwise(times)], dtype=float)
    if us.size == 0:
        return RecordingTiming(len(times), float("nan"), np.zeros(0), ())
    median = float(np.median(us))
    if median <= 0:  # more than half the stamps repeat: every interval is odd against any rate
        median = float(np.median(us[us > 0])) if (us > 0).any() else 0.0
    ratio = us / median if median > 0 else np.zeros_like(us)
    dev = np.abs(ratio - 1.0)
    odd = tuple(OddInterval(int(j) + 1, keys[j + 1], keys[j], float(us[j]) * 1e-6, float(ratio[j]))
                for j in np.flatnonzero(dev > UNEVEN_TOLERANCE))
    return RecordingTiming(len(times), median * 1e-6, dev, odd)


def check_rate(timing: RecordingTiming, fps: int, where: str) -> None:
    """Rule 1: the median interval against 1/fps; ForceoptError naming ``where`` otherwise."""
    if timing.n_frames < 2:
        return
    spacing = timing.median_s
    if not abs(spacing * fps - 1.0) <= FPS_TOLERANCE:
        rate = f"{1.0 / spacing:.4g} fps" if spacing > 0 else "no rate"
        raise ForceoptError(f"{where}: frames are {spacing:.4g} s apart (median, {rate}) but the annotation "
                            f"files are for {fps} fps ({1.0 / fps:.4g} s, ±{FPS_TOLERANCE:.1%}); pass --fps "
                            "to choose the right files, or fix the time stamps")
