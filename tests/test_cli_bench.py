"""``forceopt bench dataset|annotate`` through the CLI: one JSON object on stdout, bad flags exit 2."""

import json

from forceopt.cli.main import main


def test_bench_dataset_prints_one_json_object(capsys):
    assert main(["bench", "dataset", "--recordings", "2", "--frames", "12"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["recordings"] == 2 and out["frames"] == 24
    assert out["sequences"] == 2 * (12 - 10 + 1)  # every start whose 10 frames fit
    assert out["disk_mb"] > 0


def test_bench_dataset_rejects_non_positive_sizes(capsys):
    assert main(["bench", "dataset", "--recordings", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--recordings" in err[0]
