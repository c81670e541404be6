"""Writer -> reader round trip, clip cutting, ground-truth windows, and byte-determinism."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from forceopt.data.datasetforce import DatasetConfig, DatasetForce, write_dataset
from forceopt.data.fileio import TMP_MARK
from forceopt.geometry.camera import Camera
from forceopt.sim.base import SimConfig
from tests.common import assert_close, rng
from tests.data.builders import frames_for, small_dataset

L = 10


@pytest.fixture
def written(tmp_path):
    recs, objs = small_dataset(rng(1))
    cfg = DatasetConfig(camera=Camera(fx=1000.0), gravity=(0.0, 9.81, 0.0), sim=SimConfig(fps=30),
                        generator={"preset": "test", "seed": 1})
    write_dataset(tmp_path, recs, objs, cfg, frames_for(rng(2), recs), clip_length=L)
    return tmp_path, recs, objs, cfg


def test_recordings_round_trip_every_field(written):
    root, recs, objs, _ = written
    ds = DatasetForce(root, clip_length=L, objects=objs)
    got = {(r.object_name, r.clip_ind): r for r in ds.recordings()}
    assert sorted(got) == sorted((r.object_name, r.clip_ind) for r in recs)
    for r in recs:
        g = got[(r.object_name, r.clip_ind)]
        tag = f"{r.object_name}/{r.clip_ind}"
        assert (g.split, g.fps, g.timestamps, g.image_paths) == (r.split, r.fps, r.timestamps, r.image_paths)
        assert np.array_equal(g.visible, r.visible), tag
        assert np.array_equal(np.isnan(g.keypoints_px), np.isnan(r.keypoints_px)), tag
        assert_close(g.keypoints_px[g.visible], r.keypoints_px[r.visible], atol=1e-12, what=f"{tag} keypoints")
        # Quaternions are compared up to sign (q and -q are one rotation).
        sign = np.sign(np.sum(g.poses[:, 3:] * r.poses[:, 3:], axis=1, keepdims=True))
        assert_close(g.poses[:, :3], r.poses[:, :3], atol=1e-12, what=f"{tag} positions")
        assert_close(g.poses[:, 3:] * sign, r.poses[:, 3:], atol=1e-12, what=f"{tag} rotations")
        assert_close(g.contacts, r.contacts, atol=1e-12, what=f"{tag} contacts")
        for name in ("gt_states", "gt_forces", "fingertips_px"):
            a, b = getattr(g, name), getattr(r, name)
            assert (a is None) == (b is None), f"{tag} {name}"
            if a is not None:
                assert np.array_equal(np.isnan(a), np.isnan(b)), f"{tag} {name} NaN pattern"
                assert_close(np.nan_to_num(a), np.nan_to_num(b), atol=1e-12, what=f"{tag} {name}")


def test_sequences_cut_as_documented(written):
    root, recs, objs, cfg = written
    ds = DatasetForce(root, clip_length=L, objects=objs)
    # Every start i with i + L <= N, ids <object>-c<clip>-t<start>; the 9-frame recording gives none.
    expected = {f"{r.object_name}-c{r.clip_ind:03d}-t{i:04d}": (r, i)
                for r in recs for i in range(r.n_frames - L + 1)}
    assert sorted(ds.sequence_ids()) == sorted(expected)
    assert set(ds.sequence_ids("test")) == {k for k, (r, _) in expected.items() if r.split == "test"}
    for sid, (r, i) in expected.items():
        s = ds.load(sid)
        w = slice(i, i + L)
        assert s.split == r.split and s.fps == 30 and s.n_frames == L
        assert s.timestamps == r.timestamps[w] and s.frames == r.image_paths[w]
        assert np.array_equal(s.visible, r.visible[w])
        assert_close(s.keypoints_px[s.visible], r.keypoints_px[w][r.visible[w]], atol=1e-12, what=sid)
        assert_close(s.contacts, r.contacts, atol=1e-12, what=f"{sid} contacts")
        assert s.object is objs[r.object_name]
        assert s.camera == cfg.camera and tuple(s.gravity) == cfg.gravity
        if r.gt_states is not None:
            assert_close(s.gt_states, r.gt_states[w], atol=1e-12, what=f"{sid} gt_states")
            assert_close(s.gt_forces, r.gt_forces[i:i + L - 1], atol=1e-12, what=f"{sid} gt_forces")
        else:
            assert s.gt_states is None and s.gt_forces is None and not s.has_ground_truth


def test_state0_is_first_pose_with_velocities_from_the_first_poses(written):
    root, recs, objs, _ = written
    ds = DatasetForce(root, clip_length=L, objects=objs)
    r = recs[1]
    s = ds.load(f"{r.object_name}-c{r.clip_ind:03d}-t0003")
    p0, R0 = r.poses[3, :3], Rotation.from_quat(r.poses[3, 3:])
    assert_close(s.state0[:3], p0, atol=1e-12, what="p")
    assert_close(Rotation.from_quat(s.state0[3:7]).as_matrix(), R0.as_matrix(), atol=1e-12, what="q")
    # Velocities from the first four poses (forceopt.data.clips.state0_from_poses, tested there).
    from forceopt.data.clips import state0_from_poses

    assert_close(s.state0, state0_from_poses(r.poses[3:7], 30), atol=1e-12, what="state0")


def test_objects_written_in_mesh_coordinates(written):
    root, _, objs, _ = written
    obj = objs["box_a"]
    d = root / "objects_16k" / "box_a" / "google_16k"
    mesh = trimesh.load(d / "textured.obj", force="mesh", process=False)
    assert_close(mesh.vertices, obj.mesh.vertices + obj.com_in_mesh, atol=1e-12, what="obj vertices")
    import json

    kp = json.loads((d / "box_a_keypoints.json").read_text())
    assert sorted(kp) == [str(i) for i in range(10)]
    assert_close(np.array([kp[str(i)] for i in range(10)]), obj.keypoints + obj.com_in_mesh, atol=1e-15)
    assert f'<mass value="{obj.mass!r}"/>' in (d / "textured.urdf").read_text()


def test_same_input_gives_byte_identical_files(tmp_path):
    trees = []
    for name in ("a", "b"):
        recs, objs = small_dataset(rng(5))
        write_dataset(tmp_path / name, recs, objs, {"generator": {"x": 0.1}}, frames_for(rng(6), recs))
        trees.append({p.relative_to(tmp_path / name): p.read_bytes()
                      for p in sorted((tmp_path / name).rglob("*")) if p.is_file()})
    assert list(trees[0]) == list(trees[1])
    assert len(trees[0]) > 50  # annotations, objects, ground truth, config and every frame
    for rel in trees[0]:
        assert trees[0][rel] == trees[1][rel], f"{rel} differs between two writes of the same input"
    assert not [p for p in tmp_path.rglob(f"*{TMP_MARK}*")], "temporary files left behind"


def test_rewrite_into_same_root_is_stable(written):
    root, recs, objs, cfg = written
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    write_dataset(root, recs, objs, cfg, frames_for(rng(2), recs), clip_length=L)
    after = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    assert before == after


def test_objects_are_read_back_from_the_dataset(written):
    root, recs, objs, _ = written
    ds = DatasetForce(root, clip_length=L)  # no objects given: objects_16k of the dataset
    for name, obj in objs.items():
        got = ds.object(name)
        assert got.mass == obj.mass
        assert_close(got.com_in_mesh, obj.com_in_mesh, atol=1e-12, what=f"{name} COM")
        assert_close(got.inertia, obj.inertia, rtol=1e-12, atol=1e-18, what=f"{name} inertia")
        assert_close(got.keypoints, obj.keypoints, atol=1e-12, what=f"{name} keypoints")
    r = recs[0]
    rec = next(g for g in ds.recordings("train") if g.clip_ind == r.clip_ind)
    assert_close(rec.contacts, r.contacts, atol=1e-12, what="contacts through the reloaded object")


def test_catalogue_objects_need_not_be_embedded(tmp_path):
    from forceopt.objects.catalogue import get_object

    name = "standin_005_tomato_soup_can"
    gen = rng(3)
    import datetime as dt

    from tests.data.builders import make_recording

    rec = make_recording(gen, name, 4, "train", 10, dt.datetime(2020, 1, 1))
    write_dataset(tmp_path, [rec])  # objects=None: the catalogue's, not written
    assert not (tmp_path / "objects_16k").exists()
    ds = DatasetForce(tmp_path)
    s = ds.load(f"{name}-c004-t0000")
    assert s.object is get_object(name)
    assert_close(s.poses[:, :3], rec.poses[:, :3], atol=1e-12, what="positions via catalogue COM")


def test_object_keypoints_json_with_the_wrong_count(written):
    import json

    from forceopt.errors import ForceoptError

    root, *_ = written
    path = root / "objects_16k" / "box_a" / "google_16k" / "box_a_keypoints.json"
    kp = json.loads(path.read_text())
    kp["10"] = [0.0, 0.0, 0.0]
    path.write_text(json.dumps(kp))
    ds = DatasetForce(root, clip_length=L)
    with pytest.raises(ForceoptError, match=r"box_a_keypoints.json: expected keys '0'..'9' \(10 keypoints\), got 11"):
        ds.load("box_a-c000-t0000")


@pytest.mark.parametrize("name", ["novel_teddy", "novel_duck", "novel_mug"])
def test_generator_meshes_read_back_identical(tmp_path, name):
    """A novel object written by the generator's writer reads back closed, with the same mass
    properties (the teddy has vertices closer than the loader's 1e-6 weld: it used to read back open)."""
    from forceopt.data.datasetforce_read import _urdf_mass
    from forceopt.data.datasetforce_write import write_object
    from forceopt.objects.catalogue import get_object
    from forceopt.objects.ycb import load_ycb_object

    obj = get_object(name)
    write_object(tmp_path, obj)
    back = load_ycb_object(tmp_path / "objects_16k", name, mass=_urdf_mass(tmp_path / "objects_16k" / name))
    assert back.mesh.is_watertight
    assert abs(back.mass - obj.mass) <= 1e-9 * obj.mass
    np.testing.assert_allclose(back.com_in_mesh, obj.com_in_mesh, atol=1e-9)
    np.testing.assert_allclose(back.inertia, obj.inertia, atol=1e-9 * np.abs(obj.inertia).max())
