"""``forceopt data synth``: generates a readable dataset; bad flags give one-line errors."""

from __future__ import annotations

from forceopt.cli.main import main
from forceopt.data.datasetforce import DatasetForce


def test_synth_cli_micro(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "synth", "--preset", "micro", "--out", str(out), "--seed", "2",
                 "--no-render", "--quiet", "--noise-px", "0.5"]) == 0
    assert "36 frames" in capsys.readouterr().out
    ds = DatasetForce(out)
    assert len(ds.recordings()) == 3 and ds.sequence_ids()


def test_synth_cli_errors(tmp_path, capsys):
    assert main(["data", "synth", "--preset", "micro"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["data", "synth", "--preset", "micro", "--out", str(tmp_path), "--drop-prob", "2"]) == 2
    err = capsys.readouterr().err
    assert "drop_prob" in err and len(err.strip().splitlines()) == 1
