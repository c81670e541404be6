"""Time stamps are data (issue 23 §5): the rate check on the median interval, clips with a dropped
frame, a duplicate or an uneven time stamp refused by the reader with one line, jitter reported."""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pytest

from forceopt.data import timing
from forceopt.data.datasetforce import DatasetForce
from forceopt.data.datasetforce_layout import timestamps_at_fps
from forceopt.errors import ForceoptError
from tests.data import handmade as hm

ANN = "annotations"
T0 = dt.datetime(2020, 1, 1, 10, 0, 0)


def _timing(offsets_us: list[int]):
    times = [T0 + dt.timedelta(microseconds=u) for u in offsets_us]
    return timing.recording_timing(times, [str(t) for t in times])


def _even(n: int, fps: int = 30) -> list[int]:
    return [round(i * 1e6 / fps) for i in range(n)]


# ---------------------------------------------------------------------------------------------- rules
@pytest.mark.parametrize("fps", [15, 24, 25, 30, 60])
def test_writer_time_stamps_are_even_and_at_their_rate(fps):
    """What the synthetic writer (timestamps_at_fps) produces passes at its rate, with µs rounding far
    below the jitter tolerance, also over a paper-length recording."""
    keys = timestamps_at_fps(T0, 400, fps)
    t = timing.recording_timing([dt.datetime.fromisoformat(k) for k in keys], keys)
    timing.check_rate(t, fps, "x")
    assert t.odd == () and t.jitter_in(0, 400) < 1e-4 and t.even_runs() == [(0, 399)]


@pytest.mark.parametrize("real_fps, passes", [(29.97, True), (30.1, True), (29.7, False), (30.3, False),
                                              (25.0, False), (38.0, False)])
def test_the_rate_check_is_tight(real_fps, passes):
    """±0.5 % on the median interval: 29.97 fps passes as 30, 29.7 does not; 25–38 fps used to."""
    t = _timing([round(i * 1e6 / real_fps) for i in range(20)])
    if passes:
        timing.check_rate(t, 30, "rec")
    else:
        with pytest.raises(ForceoptError, match=r"rec: frames are .* s apart \(median, .* fps\) but the "
                                                r"annotation files are for 30 fps"):
            timing.check_rate(t, 30, "rec")


def test_the_median_ignores_a_few_odd_intervals():
    us = _even(20)
    us[10:] = [u + 33333 for u in us[10:]]  # a dropped frame: still 30 fps by the median
    t = _timing(us)
    timing.check_rate(t, 30, "rec")
    (o,) = t.odd
    assert o.frame == 10 and o.kind == "1 dropped frame" and abs(o.ratio - 2.0) < 1e-3
    assert t.even_runs() == [(0, 9), (10, 19)]
    assert t.odd_in(0, 10) == [] and t.odd_in(9, 11) == [o] and t.odd_in(10, 20) == []


@pytest.mark.parametrize("shift, kind", [(-1.0, "a duplicate time stamp"), (2.0, "2 dropped frames"),
                                         (0.3, "an uneven interval"), (-0.15, "an uneven interval")])
def test_kinds_of_odd_interval(shift, kind):
    """``shift``: frame 8 onwards moved by this many intervals."""
    us = _even(20)
    step = us[8] - us[7]
    us[8:] = [u + round(shift * step) for u in us[8:]]
    (o, *_) = _timing(us).odd
    assert o.frame == 8 and o.kind == kind


def test_jitter_within_the_tolerance_is_not_odd():
    us = _even(20)
    us[5] += 1000  # 3 % of an interval: jitter, not refused
    t = _timing(us)
    assert t.odd == () and 0.029 < t.jitter_in(0, 10) < 0.031 and t.jitter_in(7, 17) < 1e-4


# ---------------------------------------------------------------------------------------------- reader
def _retime(root, mapping: dict[str, str]) -> None:
    """Rename time stamps in every time-keyed annotation file of the handmade dataset."""
    for name in ("train_time_to_clip_ind.json", "time_to_obj_state_fps_30.json", "time_to_keypoint_fps_30.json"):
        path = root / ANN / name
        data = json.loads(path.read_text())
        data[hm.OBJECT] = {mapping.get(k, k): v for k, v in data[hm.OBJECT].items()}
        path.write_text(json.dumps(data))
    path = root / ANN / "train_cleaned_start_states.json"
    starts = json.loads(path.read_text())
    path.write_text(json.dumps({"timestamps": [mapping.get(k, k) for k in starts["timestamps"]]}))


def _shift_from(root, frame: int, us: int) -> None:
    ts = hm.times()
    _retime(root, {t: str(dt.datetime.fromisoformat(t) + dt.timedelta(microseconds=us))
                   for t in ts[frame:]})


def _open(root):
    return DatasetForce(root, objects={hm.OBJECT: hm.hammer()})


def test_a_dropped_frame_refuses_the_clips_that_contain_it(tmp_path):
    hm.write(tmp_path)
    _shift_from(tmp_path, 8, 33333)  # frame 8 comes two intervals after frame 7
    ds = _open(tmp_path)
    assert ds.sequence_ids() == ["048_hammer-c007-t0000", "048_hammer-c007-t0002"]  # listed, not hidden
    assert ds.uneven_sequences() == ds.sequence_ids()
    t8 = str(dt.datetime.fromisoformat(hm.times()[8]) + dt.timedelta(microseconds=33333))
    with pytest.raises(ForceoptError) as info:
        ds.load("048_hammer-c007-t0002")
    msg = str(info.value)
    assert "\n" not in msg
    for words in ("train_time_to_clip_ind.json: sequence 048_hammer-c007-t0002: time stamps not evenly spaced",
                  f"frame 8 of 048_hammer clip 7 (frame 6 of the sequence), at {t8}",
                  "comes 0.06667 s after the previous frame, 2.00x the median interval 0.03333 s: 1 dropped frame",
                  "no 10-frame clip of this recording is evenly spaced (runs: frames 0-7, 8-11)",
                  "or fix the time stamps"):
        assert words in msg, msg
    assert ds.time_stamp_problem("048_hammer-c007-t0000") is not None


def test_an_evenly_spaced_clip_is_suggested_and_loads(tmp_path):
    hm.write(tmp_path)
    _shift_from(tmp_path, 1, 33333)  # frames 1-11 evenly spaced; clip t0002 (frames 2-11) avoids the gap
    ds = _open(tmp_path)
    assert ds.uneven_sequences() == ["048_hammer-c007-t0000"]
    assert "instead (frames 1-11, e.g. 048_hammer-c007-t0002)" in ds.time_stamp_problem("048_hammer-c007-t0000")
    seq = ds.load("048_hammer-c007-t0002")
    assert seq.meta["time_jitter"] < 1e-3 and seq.n_frames == 10


def test_a_duplicate_instant_is_refused(tmp_path):
    """Two frames stamped at the same instant (spelled differently, so both keys survive the JSON)."""
    hm.write(tmp_path)
    ts = hm.times()
    same = dt.datetime.fromisoformat(ts[4]).isoformat(sep="T")  # frame 5 at frame 4's instant
    _retime(tmp_path, {ts[5]: same})
    msg = _open(tmp_path).time_stamp_problem("048_hammer-c007-t0000")
    assert "0.00x the median interval" in msg and "a duplicate time stamp" in msg


def test_a_time_stamp_listed_twice_in_a_file_is_refused(tmp_path):
    """A key twice in one JSON object: json.load would keep the last entry silently."""
    hm.write(tmp_path)
    path = tmp_path / ANN / "time_to_obj_state_fps_30.json"
    t = hm.times()[3]
    text = path.read_text()
    entry = json.dumps({t: json.loads(text)[hm.OBJECT][t]})[1:-1]
    path.write_text(text.replace(entry, entry + ", " + entry, 1))
    with pytest.raises(ForceoptError, match=f"malformed JSON in .*time_to_obj_state_fps_30.json: key '{t}' "
                                            "occurs twice in one object"):
        _open(tmp_path)


def test_jitter_loads_and_is_reported(tmp_path):
    hm.write(tmp_path)
    _retime(tmp_path, {hm.times()[5]: str(dt.datetime.fromisoformat(hm.times()[5]) + dt.timedelta(microseconds=800))})
    ds = _open(tmp_path)
    assert ds.uneven_sequences() == []
    assert ds.jittery_sequences() == ds.sequence_ids()
    assert 0.02 < ds.load("048_hammer-c007-t0000").meta["time_jitter"] < 0.03


def test_the_embedded_demo_data_is_evenly_spaced():
    from forceopt.data.default import default_data_root

    ds = DatasetForce(default_data_root())
    assert ds.uneven_sequences() == [] and ds.jittery_sequences() == []
    assert max(ds.time_jitter(s) for s in ds.sequence_ids()) < 1e-4
    assert np.isclose(ds.load(ds.sequence_ids("test")[0]).meta["time_jitter"], 0.0, atol=1e-4)


def test_synth_output_is_evenly_spaced(tmp_path):
    """``forceopt data synth``'s writer (timestamps_at_fps) passes the check, at its own rate."""
    from forceopt.data.synth import generate

    ds = DatasetForce(generate("micro", 3, tmp_path / "m", progress=False))
    assert ds.sequence_ids() and ds.uneven_sequences() == [] and ds.jittery_sequences() == []
