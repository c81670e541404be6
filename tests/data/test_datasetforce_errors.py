"""Bad input to the reader and writer: each a one-line ForceoptError naming the file/input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forceopt.data.datasetforce import DatasetForce, write_dataset
from forceopt.errors import ForceoptError
from tests.common import rng
from tests.data import handmade as hm
from tests.data.builders import small_dataset

ANN = "annotations"


def _open(root, **kw):
    return DatasetForce(root, objects={hm.OBJECT: hm.hammer()}, **kw)


def _edit(path, fn):
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def _raises(match, fn, *args, **kw):
    with pytest.raises(ForceoptError, match=match) as info:
        fn(*args, **kw)
    assert "\n" not in str(info.value)
    return info


@pytest.mark.parametrize("name", ["time_to_keypoint_fps_30.json", "train_cleaned_start_states.json",
                                  "clean_clip_to_contact_point.json"])
def test_missing_annotation_file(tmp_path, name):
    hm.write(tmp_path)
    (tmp_path / ANN / name).unlink()
    _raises(f"missing annotation file: .*{name}", _open, tmp_path)


def test_missing_every_split_file_and_pose_file(tmp_path):
    hm.write(tmp_path)
    (tmp_path / ANN / "time_to_obj_state_fps_30.json").unlink()
    _raises("missing annotation file: .*time_to_obj_state_fps_30.json", _open, tmp_path)
    for s in ("train", "test"):
        (tmp_path / ANN / f"{s}_time_to_clip_ind.json").unlink()
    _raises("missing annotation file: .*train_time_to_clip_ind.json", _open, tmp_path)
    _raises("has no annotations/ directory", DatasetForce, tmp_path / "nowhere")


def test_malformed_json_names_file_and_position(tmp_path):
    hm.write(tmp_path)
    path = tmp_path / ANN / "clean_clip_to_contact_point.json"
    path.write_text('{"048_hammer": {"7": ')
    _raises(r"malformed JSON in .*clean_clip_to_contact_point.json: .* line 1 column 22 \(char 21\)",
            _open, tmp_path)


def test_unknown_object(tmp_path):
    hm.write(tmp_path)
    for p in (tmp_path / ANN).glob("*.json"):
        p.write_text(p.read_text().replace(hm.OBJECT, "zz_no_such_object"))
    ds = DatasetForce(tmp_path)  # listing needs no object
    assert ds.sequence_ids() == ["zz_no_such_object-c007-t0000", "zz_no_such_object-c007-t0002"]
    _raises("unknown object 'zz_no_such_object'.*time_to_obj_state_fps_30.json.*nor in the catalogue",
            ds.load, "zz_no_such_object-c007-t0000")


def test_clip_spanning_two_clip_indices(tmp_path):
    hm.write(tmp_path, extra_clip=True)
    start = hm.times()[3]
    _raises(f"train_time_to_clip_ind.json: the 10-frame clip of 048_hammer starting at {start} spans "
            "clip indices 7 and 8", _open, tmp_path, strict=True)
    ds = _open(tmp_path)  # the default, as the authors' loader: dropped, and counted
    assert ds.sequence_ids() == ["048_hammer-c007-t0000", "048_hammer-c007-t0002"]
    assert ds.n_dropped_spanning == 1 and ds.dropped_spanning[0][2] == start


def test_timestamps_checked_against_the_frame_rate(tmp_path):
    hm.write(tmp_path)
    ann = tmp_path / ANN
    for name in ("time_to_obj_state_fps_30.json", "time_to_keypoint_fps_30.json"):
        (ann / name).rename(ann / name.replace("_30", "_60"))  # files claim 60 fps, times are 1/30 s apart
    _raises(r"048_hammer clip 7: frames are 0.03333 s apart \(median, 30 fps\) but the annotation files are for 60 fps",
            _open, tmp_path)


def test_several_frame_rates_need_fps(tmp_path):
    import shutil

    hm.write(tmp_path)
    ann = tmp_path / ANN
    for name in ("time_to_obj_state_fps_30.json", "time_to_keypoint_fps_30.json"):
        shutil.copy(ann / name, ann / name.replace("_30", "_15"))
    _raises("several frame rates \\[15, 30\\]; choose one with --fps", _open, tmp_path)
    assert _open(tmp_path, fps=30).fps == 30
    _raises("fps: no time_to_obj_state_fps_24.json", _open, tmp_path, fps=24)


def test_non_numeric_keypoint_coordinate(tmp_path):
    hm.write(tmp_path)
    t = hm.times()[1]

    def bad_x(d):
        d[hm.OBJECT][t]["3"] = {"x": "12.5px", "y": 3.0, "label": 1}

    _edit(tmp_path / ANN / "time_to_keypoint_fps_30.json", bad_x)
    _raises(f"time_to_keypoint_fps_30.json: 048_hammer at {t}: point 3: x '12.5px' is not a number",
            _open(tmp_path).load, "048_hammer-c007-t0000")


@pytest.mark.parametrize("x, y", [(5000.0, 500.0), (-2000.0, 500.0), (900.0, -1200.0), (900.0, 3300.0)])
def test_a_keypoint_far_outside_the_image(tmp_path, x, y):
    """More than one image size off the 1920x1080 image is refused (was: accepted at 5,000 px); a point
    of an object partly out of view, just past the border, is kept."""
    hm.write(tmp_path)
    t = hm.times()[1]
    _edit(tmp_path / ANN / "time_to_keypoint_fps_30.json",
          lambda d: d[hm.OBJECT][t].update({"2": {"x": x, "y": y, "label": 1}}))
    _raises(f"time_to_keypoint_fps_30.json: 048_hammer at {t}: point 2 at .* px lies more than one image size "
            "outside the 1920x1080 image", _open(tmp_path).load, "048_hammer-c007-t0000")
    _edit(tmp_path / ANN / "time_to_keypoint_fps_30.json",
          lambda d: d[hm.OBJECT][t].update({"2": {"x": 2100.0, "y": -300.0, "label": 1}}))
    seq = _open(tmp_path).load("048_hammer-c007-t0000")
    assert seq.visible[1, 2] and seq.keypoints_px[1, 2, 0] == 2100.0


def test_nan_coordinates(tmp_path):
    hm.write(tmp_path)
    t = hm.times()[1]

    def nan_x(d):
        d[hm.OBJECT][t]["0"] = {"x": float("nan"), "y": 3.0, "label": 1}

    _edit(tmp_path / ANN / "time_to_keypoint_fps_30.json", nan_x)
    _raises(f"time_to_keypoint_fps_30.json: 048_hammer at {t}: point 0 has label 1 but NaN coordinates",
            _open(tmp_path).load, "048_hammer-c007-t0000")


def test_nan_pose(tmp_path):
    hm.write(tmp_path)
    t = hm.times()[3]
    _edit(tmp_path / ANN / "time_to_obj_state_fps_30.json",
          lambda d: d[hm.OBJECT][t].update(position=[0.1, float("nan"), 0.8]))
    _raises(f"time_to_obj_state_fps_30.json: 048_hammer at {t}: position: NaN", _open(tmp_path).load,
            "048_hammer-c007-t0000")


def test_keypoints_with_the_wrong_count(tmp_path):
    hm.write(tmp_path)
    t = hm.times()[0]
    _edit(tmp_path / ANN / "time_to_keypoint_fps_30.json",
          lambda d: d[hm.OBJECT][t].update({"10": {"x": 1.0, "y": 1.0, "label": 0}}))
    _raises(f"time_to_keypoint_fps_30.json: 048_hammer at {t}: expected at most 10 points .* got 11",
            _open(tmp_path).load, "048_hammer-c007-t0002")


def test_contact_points_with_the_wrong_count(tmp_path):
    hm.write(tmp_path)
    _edit(tmp_path / ANN / "clean_clip_to_contact_point.json",
          lambda d: d[hm.OBJECT]["7"]["contact_point"].pop())
    _raises(r"clean_clip_to_contact_point.json: 048_hammer clip 7: expected shape \(5, 3\), got \(4, 3\)",
            _open(tmp_path).load, "048_hammer-c007-t0000")


def test_unknown_sequence_lists_close_matches(tmp_path):
    hm.write(tmp_path)
    _raises("unknown sequence '048_hammer-c007-t0001' in .*did you mean 048_hammer-c007-t000[02]",
            _open(tmp_path).load, "048_hammer-c007-t0001")
    _raises("unknown sequence 'nonsense'.*forceopt data list", _open(tmp_path).load, "nonsense")
    _raises("split: 'val' not in this dataset", _open(tmp_path).sequence_ids, "val")


def test_writer_rejects_inconsistent_recordings(tmp_path):
    recs, objs = small_dataset(rng(0))
    _raises("recording box_a/0 given twice", write_dataset, tmp_path, [recs[0], recs[0]], objs)
    _raises(r"objects: no object for \['box_b'\]", write_dataset, tmp_path, recs, {"box_a": objs["box_a"]})
    _raises("config: unknown keys", write_dataset, tmp_path, recs, objs, {"camra": {}})
    _raises(r"images box_a/0: expected \(12, H, W, 3\) uint8", write_dataset, tmp_path, recs, objs, None,
            {("box_a", 0): np.zeros((3, 4, 4, 3), np.uint8)})
    _raises("recordings: empty list", write_dataset, tmp_path, [], objs)
