"""The synthetic generator: ground truth is exactly PyBullet's effect of the true forces, forces are
physically valid, noise-free annotations are projections of the true states, output is deterministic."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forceopt.data.datasetforce import DatasetForce
from forceopt.data.synth import SplitPlan, SynthConfig, generate, make_config, synthesize
from forceopt.errors import ForceoptError
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.geometry.projection import state_to_keypoints_px
from forceopt.objects.catalogue import get_object
from forceopt.sim import SimConfig, make_simulator
from forceopt.wrench import friction_cone_margin, normal_and_tangential
from tests.common import assert_close

QUIET = {"noise_px": 0.0, "drop_prob": 0.0, "outlier_prob": 0.0}


@pytest.fixture(scope="module")
def micro_root(tmp_path_factory) -> Path:
    """A noise-free micro dataset on disk (3 recordings of 12 frames, one per split, rendered)."""
    return generate("micro", seed=3, out=tmp_path_factory.mktemp("micro"), progress=False, **QUIET)


@pytest.fixture(scope="module")
def micro_recordings():
    cfg = make_config("micro", seed=5, render=False, **QUIET)
    recs, objects = synthesize(cfg, progress=False)
    return cfg, recs, objects


def test_ground_truth_states_are_a_fresh_pybullet_rollout(micro_root, micro_recordings):
    synth_cfg, recs, objects = micro_recordings
    assert synth_cfg.force_frame == "body"  # the generator's default, which the rollout must replay
    sim = make_simulator("pybullet")
    cfg = SimConfig(fps=synth_cfg.fps, sim_hz=synth_cfg.sim_hz, force_frame=synth_cfg.force_frame)
    for sr in recs:  # in memory: the very same chained rollout, bit for bit
        r = sr.recording
        fresh = sim.rollout_object(objects[r.object_name], r.gt_states[0], r.gt_forces, r.contacts, cfg)
        assert np.array_equal(fresh, r.gt_states)
    # From the files (states, forces, contact points as read back), with the generator's object.
    # Not bit-exact: the reader rebuilds com_in_mesh from the OBJ (~1e-18 m off), and a squeezing grasp
    # can amplify input perturbations over a recording (world frame: see SynthConfig.grip_range).
    ds = DatasetForce(micro_root)
    cfg = ds.sim_config  # the settings the dataset records
    assert cfg.force_frame == "body"
    file_recs = ds.recordings()
    assert {r.split for r in file_recs} == {"train", "val", "test"}
    for r in file_recs:
        fresh = sim.rollout_object(get_object(r.object_name), r.gt_states[0], r.gt_forces, r.contacts, cfg)
        assert_close(fresh, r.gt_states, atol=1e-9, what=f"{r.object_name}/{r.clip_ind} states")


def test_forces_push_and_stay_in_their_cones(micro_recordings):
    cfg, recs, _ = micro_recordings
    for sr in recs:
        rec = sr.recording
        R = Rotation.from_quat(rec.gt_states[:-1, 3:7]).as_matrix()
        normals = np.einsum("tij,kj->tki", R, sr.grasp.normals)
        fn, _ = normal_and_tangential(rec.gt_forces, normals)
        # exact up to float rounding: the generator snaps the SOCP's solution onto the cones
        assert fn.min() >= cfg.min_normal - 1e-9
        assert friction_cone_margin(rec.gt_forces, normals, cfg.mu).min() >= -1e-9
        assert sr.tracking.exact.all()


def test_tracking_follows_the_target_motion(micro_recordings):
    _, recs, _ = micro_recordings
    for sr in recs:
        assert sr.tracking.position_error.max() < 5e-3  # m
        assert sr.tracking.rotation_error.max() < 0.05  # rad


def test_noise_free_annotations_are_projections_of_the_true_states(micro_root):
    ds = DatasetForce(micro_root)
    for r in ds.recordings():
        obj = ds.object(r.object_name)
        px = state_to_keypoints_px(r.gt_states, obj.keypoints, DATASETFORCE_CAMERA)
        assert r.visible.any()
        assert_close(r.keypoints_px[r.visible], px[r.visible], atol=1e-6, what="keypoints px")
        tips = state_to_keypoints_px(r.gt_states, r.contacts, DATASETFORCE_CAMERA)
        seen = np.isfinite(r.fingertips_px).all(-1)
        assert_close(r.fingertips_px[seen], tips[seen], atol=1e-6, what="fingertips px")
        assert_close(r.poses, r.gt_states[:, :7], atol=1e-9, what="pose annotation")


def _file_hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_byte_identical_files(tmp_path):
    tiny = {"min_frames": 10, "plan": make_config("micro").plan[:2]}
    a = _file_hashes(generate("micro", seed=7, out=tmp_path / "a", progress=False, **tiny))
    b = _file_hashes(generate("micro", seed=7, out=tmp_path / "b", progress=False, **tiny))
    c = _file_hashes(generate("micro", seed=8, out=tmp_path / "c", progress=False, **tiny))
    assert len(a) > 20 and any(k.endswith(".jpeg") for k in a)
    assert a == b

    # the output does not depend on how recordings are spread over worker processes (chunks of 4)
    many = {"min_frames": 10, "render": False, "plan": (SplitPlan("standin_005_tomato_soup_can", "train", 3, 30),
                                                        SplitPlan("standin_048_hammer", "val", 3, 30))}
    serial = _file_hashes(generate("micro", seed=1, out=tmp_path / "s", progress=False, **many))
    assert _file_hashes(generate("micro", seed=1, out=tmp_path / "p", progress=False, jobs=2, **many)) == serial
    assert a["synthetic/ground_truth.npz"] != c["synthetic/ground_truth.npz"]


def test_splits_have_disjoint_grasps(micro_recordings):
    _, recs, _ = micro_recordings
    by_split = {}
    for sr in recs:
        by_split.setdefault(sr.recording.split, []).append(sr.recording.contacts)
    splits = sorted(by_split)
    for i, s in enumerate(splits):
        for t in splits[i + 1:]:
            for ca in by_split[s]:
                for cb in by_split[t]:
                    assert np.abs(ca - cb).max() > 1e-6


def test_saved_generator_config_reloads(micro_root):
    import json

    saved = json.loads((micro_root / "synthetic" / "config.json").read_text())["generator"]
    assert len(saved["recordings"]) == 3
    assert SynthConfig.from_dict(saved) == make_config("micro", seed=3, **QUIET)


def test_bad_configuration_is_rejected():
    with pytest.raises(ForceoptError, match="preset"):
        make_config("huge")
    with pytest.raises(ForceoptError, match="unknown settings"):
        make_config("demo", noise=3.0)
    with pytest.raises(ForceoptError, match="drop_prob"):
        make_config("demo", drop_prob=1.5)
