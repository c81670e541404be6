"""Body-frame forces end to end: the generator (whose default it is) and the fit agree on
``force_frame="body"``, and then the frame-start net torque is recovered exactly (the squeeze is an
exact null space), unlike the world-frame hold whose squeeze term the prior decides; data that records
no frame reads as world."""

from __future__ import annotations

from forceopt.bench.fit import fit_one


def test_generator_and_fit_in_the_body_frame(tmp_path):
    from forceopt.data.datasetforce import DatasetForce
    from forceopt.data.synth import generate

    root = generate("micro", 0, tmp_path / "body", progress=False, noise_px=0.0, drop_prob=0.0,
                    outlier_prob=0.0, render=False, force_frame="body")
    sid = sorted(DatasetForce(root).sequence_ids("test"))[0]
    assert DatasetForce(root).load(sid).force_frame == "body"  # the reader carries the generator's frame
    rec = fit_one(str(root), sid, "minnorm", "truth", force_frame=None)  # ... and the fit follows it
    assert rec["status"] == "converged"
    assert rec["kp_error_px"] < 1e-3
    assert rec["net_force_rel_error"] < 1e-3
    assert rec["net_torque_rel_error"] < 1e-3  # world frame on the same preset: ~1.7e-2


def test_the_generator_defaults_to_the_body_frame_and_records_it(micro_dataset):
    from forceopt.data.datasetforce import DatasetForce

    ds = DatasetForce(micro_dataset)  # generated without a force_frame override
    assert ds.config.sim.force_frame == ds.sim_config.force_frame == "body"
    assert ds.config.generator["force_frame"] == "body"
    assert ds.load(sorted(ds.sequence_ids("test"))[0]).force_frame == "body"


def test_world_frame_and_unrecorded_datasets_read_as_world(tmp_path):
    """Asked for, the world frame is recorded; a config from before the frame was recorded (no
    ``force_frame`` key) and one with no simulation settings at all (the authors' release) read as
    world, whatever the generator's default."""
    import json

    from forceopt.data.datasetforce import DatasetForce
    from forceopt.data.synth import generate
    from forceopt.data.synth.config import SynthConfig

    root = generate("micro", 0, tmp_path / "world", progress=False, render=False, force_frame="world")
    sid = sorted(DatasetForce(root).sequence_ids("test"))[0]
    assert DatasetForce(root).load(sid).force_frame == "world"
    path = root / "synthetic" / "config.json"
    cfg = json.loads(path.read_text())
    for sim in ({k: v for k, v in cfg["sim"].items() if k != "force_frame"}, None):
        path.write_text(json.dumps({**cfg, "sim": sim}))
        ds = DatasetForce(root)
        assert ds.load(sid).force_frame == ds.sim_config.force_frame == "world"
        assert ds.sim_config.fps == ds.fps == 30
    old = {k: v for k, v in cfg["generator"].items() if k != "force_frame"}
    assert SynthConfig.from_dict(old).force_frame == "world"
    assert SynthConfig().force_frame == "body"


def test_an_unknown_force_frame_is_refused_before_any_work():
    import pytest

    from forceopt.data.synth import make_config
    from forceopt.errors import ForceoptError

    with pytest.raises(ForceoptError, match="force_frame: expected one of world, body, got 'up'"):
        make_config("micro", force_frame="up")


def test_the_benchmark_floor_linearises_in_the_data_force_frame(micro_dataset, monkeypatch):
    """The floor row (a smoother linearised at the true trajectory) must use the data's frame: a
    world-frame model of body-frame data would not pass through the true keypoints."""
    import dataclasses

    import numpy as np

    from forceopt.bench.fit import floor_one
    from forceopt.data.datasetforce import DatasetForce
    from forceopt.fit import pipeline

    ds = DatasetForce(micro_dataset)
    seq = ds.load(sorted(ds.sequence_ids("test"))[0])
    seq = dataclasses.replace(seq, state0=seq.gt_states[0].copy())
    frames, make = [], pipeline.make_frame_model
    monkeypatch.setattr(pipeline, "make_frame_model", lambda cfg, obj, config: frames.append(
        config.force_frame) or make(cfg, obj, config))
    rec = floor_one(seq, 0.0)
    assert frames == ["body"] == [seq.force_frame]
    assert np.isfinite(rec["net_force_rel_error"]) and rec["net_force_rel_error"] < 1e-2


def test_a_world_frame_fit_reports_no_torque_uncertainty():
    """Held in the world frame the net torque depends on the unobservable split: the outputs say so and
    claim no uncertainty for it; in the body frame they report both."""
    import numpy as np

    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.fit.outputs import sidecar_record
    from tests.fit.synthetic import make_sequence

    seq = make_sequence(2, n_frames=6)
    for frame, observable in (("world", False), ("body", True)):
        r = fit_sequence(seq, FitConfig(), force_frame=frame)
        assert r.force_frame == frame and r.net_torque_observable is observable
        side = sidecar_record(r)
        assert side["net_torque_observable"] is observable and r.summary_dict()["net_torque_observable"] is observable
        assert np.isfinite(side["net_force_std_N"]).all()
        assert (side["net_torque_std_Nm"] is None) is not observable
