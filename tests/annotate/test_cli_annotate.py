"""`forceopt poses` and `forceopt contacts` through forceopt.cli.main.main on a small written dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forceopt.cli.main import main
from forceopt.fit.batch_store import safe_name
from tests.annotate.synthetic import write_box_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("box_data")
    truth = write_box_dataset(root, seed=2)
    return root, truth


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("forceopt: error: ") and "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("source", ["annotated", "true", "pnp"])
def test_contacts_command_recovers_the_recording_contacts(dataset, tmp_path, capsys, source):
    root, truth = dataset
    seq_id = "test_box-c001-t0002"
    rc = main(["contacts", "--sequence", seq_id, "--data", str(root), "--out", str(tmp_path), "--json",
               "--poses", source])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((tmp_path / f"{safe_name(seq_id)}.json").read_text())
    assert printed["contacts_m"] == written["contacts_m"]
    _, contacts = truth[("test", 1)]
    assert np.abs(np.array(written["contacts_m"]) - contacts).max() <= 1e-4
    assert max(written["error_m"]) <= 1e-4
    assert written["n_frames_used"] == 16 and written["clip_ind"] == 1


def test_contacts_on_the_sequence_frames_only(dataset, tmp_path, capsys):
    root, _ = dataset
    assert main(["contacts", "--sequence", "test_box-c000-t0003", "--data", str(root), "--out", str(tmp_path),
                 "--frames", "sequence"]) == 0
    out = capsys.readouterr().out
    assert "thumb" in out and "pinky" in out
    written = json.loads((tmp_path / f"{safe_name('test_box-c000-t0003')}.json").read_text())
    assert written["n_frames_used"] == 10
    assert np.nanmax(np.array(written["error_m"], float)) <= 1e-4


def test_poses_command_for_a_split(dataset, tmp_path, capsys):
    root, truth = dataset
    assert main(["poses", "--split", "train", "--data", str(root), "--out", str(tmp_path), "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == 7  # 16 frames, clips of 10, stride 1
    assert all(s["error_reference"] == "ground_truth" for s in lines)
    assert max(s["median_rotation_error"] for s in lines) <= 1e-10
    first = json.loads((tmp_path / f"{safe_name(lines[0]['sequence'])}.json").read_text())
    poses, _ = truth[("train", 0)]
    got = np.array([fr["position"] + fr["quaternion_xyzw"] for fr in first["frames"]])
    sign = np.sign((got[:, 3:] * poses[:10, 3:]).sum(1, keepdims=True))
    assert np.abs(got[:, :3] - poses[:10, :3]).max() <= 1e-6
    assert np.abs(got[:, 3:] * sign - poses[:10, 3:]).max() <= 1e-6
    with np.load(tmp_path / f"{safe_name(lines[0]['sequence'])}.npz") as z:
        assert z["poses"].shape == (10, 7) and z["solved"].all()


@pytest.mark.parametrize("argv, message", [
    (["poses"], "exactly one of --sequence ID or --split S"),
    (["poses", "--sequence", "a", "--split", "train"], "exactly one of"),
    (["poses", "--sequence", "test_box-c000-t9999"], "unknown sequence 'test_box-c000-t9999'"),
    (["contacts"], "--sequence ID is required"),
    (["contacts", "--sequence", "test_box-c00-t0001"], "did you mean"),
])
def test_bad_input_exits_2_with_one_line(dataset, capsys, argv, message):
    root, _ = dataset
    assert main(argv + ["--data", str(root)]) == 2
    assert message in _one_line_error(capsys)


def test_contacts_without_fingertip_annotations_exits_2(tmp_path, capsys):
    write_box_dataset(tmp_path, seed=3, n_frames=10, fingertips=False)
    assert main(["contacts", "--sequence", "test_box-c000-t0000", "--data", str(tmp_path)]) == 2
    assert "no fingertip annotations" in _one_line_error(capsys)


def test_missing_data_dir_exits_2(tmp_path, capsys):
    assert main(["contacts", "--sequence", "x", "--data", str(tmp_path / "nope")]) == 2
    assert "does not exist" in _one_line_error(capsys)
