"""`forceopt data show` on a long sequence draws a bounded number of frames (issue 24 §7: all 1,500
frames of a clip took 5.7 GB and made an 1100×66040 px sheet)."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from forceopt.cli.main import main
from forceopt.data.datasetforce import write_dataset
from forceopt.data.show import ShowConfig, drawn_frames
from forceopt.errors import ForceoptError
from tests.common import rng
from tests.data.builders import frames_for, small_dataset


def test_drawn_frames_keep_the_ends_and_spread_evenly():
    assert drawn_frames(10, 60) == list(range(10))
    many = drawn_frames(1500, 60)
    assert len(many) == 60 and many[0] == 0 and many[-1] == 1499
    assert max(np.diff(many)) - min(np.diff(many)) <= 1
    with pytest.raises(ForceoptError, match="max_frames: must be a whole number >= 2"):
        ShowConfig(max_frames=1)


def test_show_thins_a_sequence_longer_than_max_frames(tmp_path, capsys):
    recs, objs = small_dataset(rng(0))
    frames = {k: np.full_like(v, 40 * i) for i, (k, v) in enumerate(frames_for(rng(1), recs, size=16).items())}
    root = tmp_path / "ds"
    write_dataset(root, recs, objs, None, frames)
    out = tmp_path / "out"
    sid = "box_a-c001-t0002"
    assert main(["data", "show", "--data", str(root), "--sequence", sid, "--max-frames", "4", "--out",
                 str(out)]) == 0
    capsys.readouterr()
    assert iio.imread(out / f"{sid}.gif").shape[0] == 4  # frames 0, 3, 6, 9 of 10
    full = tmp_path / "full"
    assert main(["data", "show", "--data", str(root), "--sequence", sid, "--out", str(full)]) == 0
    assert iio.imread(full / f"{sid}.gif").shape[0] == 10
    thin, whole = Image.open(out / f"{sid}_sheet.png").size, Image.open(full / f"{sid}_sheet.png").size
    assert thin[1] < whole[1]
    assert main(["data", "show", "--data", str(root), "--sequence", sid, "--max-frames", "0", "--out",
                 str(tmp_path / "x")]) == 2
    assert "max_frames: must be a whole number >= 2, got 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
