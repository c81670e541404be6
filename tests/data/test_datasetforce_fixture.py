"""The reader against a dataset written by hand in the authors' layout (tests/data/handmade.py)."""

from __future__ import annotations

import numpy as np

from forceopt.conventions import default_gravity
from forceopt.data.datasetforce import DatasetForce
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from tests.common import assert_close
from tests.data import handmade as hm


def _open(tmp_path, **kw):
    hm.write(tmp_path)
    return DatasetForce(tmp_path, objects={hm.OBJECT: hm.hammer()}, **kw)


def test_splits_ids_and_dropped_starts(tmp_path):
    ds = _open(tmp_path)
    assert ds.splits == ("train", "test") and ds.fps == 30
    # Start 3 has only 9 frames left and the day-old start belongs to no clip: both dropped.
    assert ds.sequence_ids() == ["048_hammer-c007-t0000", "048_hammer-c007-t0002"]
    assert ds.sequence_ids("test") == []
    assert ds.sequence_ids("train") == ds.sequence_ids()


def test_poses_are_converted_from_mesh_origin_and_w_first(tmp_path):
    s = _open(tmp_path).load("048_hammer-c007-t0002")
    ts = hm.times()
    assert s.timestamps == tuple(ts[2:12]) and s.n_frames == 10
    for j in range(10):
        assert_close(s.poses[j, :3], np.array(hm.mesh_position(j + 2)) + hm.COM_OFFSET_WORLD, atol=1e-12)
        # xyzw of a 90° turn about z, up to sign.
        assert_close(np.abs(s.poses[j, 3:]), [0.0, 0.0, hm.S, hm.S], atol=1e-12)
    # Contacts: mesh coordinates minus the COM.
    assert_close(s.contacts, np.array(hm.CONTACTS_MESH) - hm.COM_IN_MESH, atol=1e-12)
    # state0: the first pose, v = 1 cm per frame along x at 30 fps, no rotation.
    assert_close(s.state0[:3], s.poses[0, :3], atol=1e-12)
    assert_close(s.state0[7:10], [0.3, 0.0, 0.0], atol=1e-9)
    assert_close(s.state0[10:13], np.zeros(3), atol=1e-9)
    # No synthetic config: DatasetForce's camera and gravity; no ground truth.
    assert s.camera == DATASETFORCE_CAMERA and tuple(s.gravity) == default_gravity()
    assert s.gt_states is None and s.gt_forces is None and s.fingertips_px is None


def test_unusable_and_missing_keypoints_are_invisible_not_faked(tmp_path):
    s = _open(tmp_path).load("048_hammer-c007-t0000")
    for i in range(10):
        for k in range(10):
            usable = not ((i == 2 and k == 3) or (i == 4 and k == 5) or i == 6)
            assert s.visible[i, k] == usable, (i, k)
            if usable:
                assert_close(s.keypoints_px[i, k], [100.0 * k + i, 50.0 + k], atol=0.0)
            else:
                assert np.isnan(s.keypoints_px[i, k]).all(), (i, k)


def test_image_addresses_with_a_site_prefix_resolve(tmp_path):
    ds = _open(tmp_path)
    s = ds.load("048_hammer-c007-t0000")
    assert s.frames[0] == "LMJTFY/images/048_hammer/image_0.jpeg"
    assert ds.frame_path(s.frames[0]) == tmp_path / "images" / "048_hammer" / "image_0.jpeg"


def test_clip_length_changes_the_cut(tmp_path):
    ds = _open(tmp_path, clip_length=4)
    assert ds.sequence_ids() == ["048_hammer-c007-t0000", "048_hammer-c007-t0002", "048_hammer-c007-t0003"]
    assert ds.load("048_hammer-c007-t0003").gt_forces is None


def test_hand_written_fingertip_file(tmp_path):
    import json

    hm.write(tmp_path)
    ts = hm.times()
    tips = {hm.OBJECT: {t: {str(k): {"x": 10.0 * k + i, "y": 7.0, "label": 3 if (i, k) == (1, 4) else 0}
                            for k in range(5)} for i, t in enumerate(ts) if i != 2}}
    (tmp_path / "annotations" / "time_to_fingertip_fps_30.json").write_text(json.dumps(tips))
    s = DatasetForce(tmp_path, objects={hm.OBJECT: hm.hammer()}).load("048_hammer-c007-t0000")
    assert s.fingertips_px.shape == (10, 5, 2)
    assert_close(s.fingertips_px[0], [[10.0 * k, 7.0] for k in range(5)], atol=0.0)
    assert np.isnan(s.fingertips_px[1, 4]).all() and np.isfinite(s.fingertips_px[1, :4]).all()
    assert np.isnan(s.fingertips_px[2]).all()  # no entry for that frame


def test_frames_without_a_pose_are_in_no_clip(tmp_path):
    import json

    hm.write(tmp_path)
    path = tmp_path / "annotations" / "time_to_obj_state_fps_30.json"
    states = json.loads(path.read_text())
    del states[hm.OBJECT][hm.times()[11]]  # the last frame: the clip starting at frame 2 needs it
    path.write_text(json.dumps(states))
    ds = DatasetForce(tmp_path, objects={hm.OBJECT: hm.hammer()}, clip_length=4)
    assert ds.sequence_ids() == ["048_hammer-c007-t0000", "048_hammer-c007-t0002", "048_hammer-c007-t0003"]
    ds = DatasetForce(tmp_path, objects={hm.OBJECT: hm.hammer()})
    assert ds.sequence_ids() == ["048_hammer-c007-t0000"]
    (rec,) = ds.recordings("train")
    assert np.isnan(rec.poses[11]).all() and np.isfinite(rec.poses[:11]).all()
