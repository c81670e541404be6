"""``forceopt data synth``: generates a readable dataset; bad flags give one-line errors."""

from __future__ import annotations

import pytest

from forceopt.cli.main import main
from forceopt.data.datasetforce import DatasetForce


def test_synth_cli_micro(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "synth", "--preset", "micro", "--out", str(out), "--seed", "2",
                 "--no-render", "--quiet", "--noise-px", "0.5"]) == 0
    assert "36 frames" in capsys.readouterr().out
    ds = DatasetForce(out)
    assert len(ds.recordings()) == 3 and ds.sequence_ids()


def test_synth_cli_force_frame_is_recorded(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "synth", "--preset", "micro", "--out", str(out), "--no-render", "--quiet",
                 "--force-frame", "world"]) == 0
    ds = DatasetForce(out)
    assert ds.sim_config.force_frame == ds.config.generator["force_frame"] == "world"
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:  # argparse's choices: exit 2 with its one-line usage error
        main(["data", "synth", "--preset", "micro", "--out", str(out), "--force-frame", "up"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--force-frame" in err


def test_synth_cli_errors(tmp_path, capsys):
    assert main(["data", "synth", "--preset", "micro", "--out", str(tmp_path), "--drop-prob", "2"]) == 2
    err = capsys.readouterr().err
    assert "drop_prob" in err and len(err.strip().splitlines()) == 1


def test_synth_cli_objects_by_name(tmp_path, capsys):
    """--objects replaces the preset's objects: a stand-in and a novel object, each with the preset's
    recording sizes and splits; the ground truth names them."""
    out = tmp_path / "ds"
    assert main(["data", "synth", "--preset", "micro", "--out", str(out), "--no-render", "--quiet",
                 "--objects", "novel_duck,standin_048_hammer"]) == 0
    assert "72 frames" in capsys.readouterr().out  # 2 objects × micro's 3 recordings of 12 frames
    ds = DatasetForce(out)
    by_object = {}
    for r in ds.recordings():
        by_object.setdefault(r.object_name, set()).add(r.split)
    assert by_object == {"novel_duck": {"train", "val", "test"}, "standin_048_hammer": {"train", "val", "test"}}


def test_synth_cli_objects_unknown(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "synth", "--preset", "micro", "--out", str(out), "--objects", "novel_duck,teapot"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'teapot'" in err and "novel_duck" in err and "standin_048_hammer" in err
    assert not out.exists()


def test_plan_for_objects_keeps_preset_rows():
    from forceopt.data.synth.config import make_config

    paper = make_config("paper")
    cfg = make_config("paper", objects=("standin_048_hammer", "novel_mug"))
    own = [p for p in paper.plan if p.object_name == "standin_048_hammer"]
    assert [p for p in cfg.plan if p.object_name == "standin_048_hammer"] == own
    # the novel object takes the first preset object not named (the pitcher's rows)
    donor = [(p.split, p.n_recordings, p.n_frames) for p in paper.plan if p.object_name == paper.plan[0].object_name]
    assert [(p.split, p.n_recordings, p.n_frames) for p in cfg.plan if p.object_name == "novel_mug"] == donor
