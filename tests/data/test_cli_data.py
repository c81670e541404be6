"""`forceopt data list|show` through forceopt.cli.main.main on a small written dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forceopt.cli.main import main
from forceopt.data.datasetforce import DatasetForce, write_dataset
from forceopt.data.default import DEMO_NAME, ensure_dataset
from tests.common import rng
from tests.data.builders import frames_for, small_dataset


def _write(root, with_images=True):
    recs, objs = small_dataset(rng(0))
    # Flat-coloured frames: GIF palette quantisation of random noise would dominate the test's time.
    frames = {k: np.full_like(v, 40 * i) for i, (k, v) in enumerate(frames_for(rng(1), recs, size=16).items())}
    write_dataset(root, recs, objs, None, frames if with_images else None)
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("cli") / "ds")


def test_list_prints_one_id_per_line_first_token(dataset, capsys):
    assert main(["data", "list", "--data", str(dataset)]) == 0
    lines = capsys.readouterr().out.splitlines()
    ds = DatasetForce(dataset)
    assert [ln.split()[0] for ln in lines] == ds.sequence_ids()
    sid, obj, split, frames = lines[0].split("\t")
    assert (obj, split, frames) == (ds.window(sid).object_name, ds.window(sid).split, "10")
    assert main(["data", "list", "--data", str(dataset), "--split", "val"]) == 0
    val = [ln.split("\t")[0] for ln in capsys.readouterr().out.splitlines()]
    assert val == ds.sequence_ids("val") and len(val) == 6


def test_list_without_data_uses_the_default_dataset(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FORCEOPT_CACHE", str(tmp_path))
    ensure_dataset(tmp_path / DEMO_NAME, lambda out: _write(out, with_images=False))  # "generated earlier"
    assert main(["data", "list"]) == 0
    assert capsys.readouterr().out.splitlines()[0].split("\t")[0] == "box_a-c000-t0000"


@pytest.mark.parametrize("with_images", [True, False])
def test_show_writes_a_png_sheet_and_a_gif(tmp_path, capsys, with_images):
    root = _write(tmp_path / "ds", with_images)
    out = tmp_path / "out"
    assert main(["data", "show", "--data", str(root), "--sequence", "box_a-c001-t0002", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    sheet, gif = out / "box_a-c001-t0002_sheet.png", out / "box_a-c001-t0002.gif"
    assert printed == [str(sheet), str(gif)]
    assert sheet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and sheet.stat().st_size > 1000
    assert gif.read_bytes()[:6] == b"GIF89a" and gif.stat().st_size > 1000
    import imageio.v3 as iio

    assert iio.imread(gif).shape[0] == 10  # one GIF frame per sequence frame
    cfg = json.loads((out / "show_config.json").read_text())
    assert cfg["sequence"] == "box_a-c001-t0002" and cfg["data"] == str(root)


@pytest.mark.parametrize("argv, message", [
    (["data", "show", "--sequence", "box_a-c000-t0099"], "unknown sequence 'box_a-c000-t0099'"),
    (["data", "show"], "--sequence: required"),
    (["data", "list", "--split", "train"], None),
])
def test_bad_input_exits_2_with_one_line(dataset, capsys, argv, message):
    if message is None:  # a missing --data directory
        argv = argv + ["--data", str(dataset.parent / "missing")]
        message = "--data: .*missing does not exist"
    else:
        argv = argv + ["--data", str(dataset)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    import re

    assert re.search(message, err), err


def test_malformed_dataset_exits_2(tmp_path, capsys):
    root = _write(tmp_path / "ds", with_images=False)
    (root / "annotations" / "time_to_keypoint_fps_30.json").write_text("{oops")
    assert main(["data", "list", "--data", str(root)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("forceopt: error: malformed JSON in ") and len(err.splitlines()) == 1


def test_first_use_generates_the_demo_and_keeps_stdout_clean(tmp_path, monkeypatch, capfd):
    """A fresh checkout: no --data, no cache. The demo is generated (the real synthetic generator) and
    stdout still holds nothing but sequence lines (PyBullet's banners go to stderr)."""
    import re

    monkeypatch.setenv("FORCEOPT_CACHE", str(tmp_path))
    assert main(["data", "list"]) == 0
    out, err = capfd.readouterr()
    lines = out.splitlines()
    assert lines and all(re.fullmatch(r"[\w.-]+-c\d{3}-t\d{4}\t[\w.-]+\t(train|val|test)\t10", ln) for ln in lines), out
    assert "generating the demo dataset" in err
    assert {ln.split("\t")[2] for ln in lines} == {"train", "val", "test"}
    assert main(["data", "list"]) == 0  # cached: not generated again
    assert "generating" not in capfd.readouterr().err
