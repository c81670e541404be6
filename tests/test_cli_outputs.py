"""One default output root: with no --out, every command writes under ./runs/<command>/ (cli.common.out_dir)."""

from __future__ import annotations

import json

from forceopt.cli.main import main
from forceopt.data.datasetforce import DatasetForce


def test_every_command_defaults_under_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["data", "synth", "--preset", "micro", "--seed", "3", "--no-render", "--quiet"]) == 0
    data = tmp_path / "runs" / "synth" / "micro-seed3"
    assert capsys.readouterr().out.startswith("runs/synth/micro-seed3\t")
    ds = DatasetForce(data)
    sid = ds.sequence_ids("test")[0]
    d = ["--data", str(data)]

    assert main(["data", "show", "--sequence", sid, *d]) == 0
    assert (tmp_path / "runs" / "show" / sid / f"{sid}.gif").is_file()
    assert main(["poses", "--sequence", sid, *d, "--json"]) == 0
    assert (tmp_path / "runs" / "poses" / f"{sid}.json").is_file()
    assert main(["contacts", "--sequence", sid, *d, "--json"]) == 0
    assert (tmp_path / "runs" / "contacts" / f"{sid}.json").is_file()
    capsys.readouterr()
    assert main(["fit", "--sequence", sid, *d, "--max-iter", "1", "--json"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["out_dir"] == f"runs/fit/{sid}" and (tmp_path / "runs" / "fit" / sid / "result.json").is_file()
    assert main(["fit", "--split", "test", *d, "--max-iter", "1", "--limit", "1", "--json"]) == 0
    assert (tmp_path / "runs" / "fit" / "test" / "pseudo_labels_test.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["contacts", "fit", "poses", "show", "synth"]
