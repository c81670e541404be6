"""Body-frame forces end to end: the generator and the fit agree on ``force_frame="body"``, and then the
frame-start net torque is recovered exactly (the squeeze is an exact null space), unlike the
world-frame hold whose squeeze term the prior decides."""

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


def test_a_world_frame_dataset_reads_as_world(micro_dataset):
    from forceopt.data.datasetforce import DatasetForce

    ds = DatasetForce(micro_dataset)
    assert ds.load(sorted(ds.sequence_ids("test"))[0]).force_frame == "world"
