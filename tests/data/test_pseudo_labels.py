"""Pseudo-label files in the authors' format {"t0__...__t9": [9][5][3]}."""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pytest

from forceopt.data.datasetforce import read_pseudo_labels, timestamps_at_fps, write_pseudo_labels
from forceopt.errors import ForceoptError
from tests.common import rng


def _labels(gen, n_clips=3):
    out = {}
    for c in range(n_clips):
        times = timestamps_at_fps(dt.datetime(2019, 1, 1, 10, c, 0), 10, 30)
        out[times] = gen.normal(size=(9, 5, 3))
    return out


def test_round_trip_exact_and_in_the_authors_layout(tmp_path):
    labels = _labels(rng(0))
    path = tmp_path / "pseudo.json"
    write_pseudo_labels(path, labels)
    raw = json.loads(path.read_text())
    first = next(iter(labels))
    assert "__".join(first) in raw
    assert np.array(raw["__".join(first)]).shape == (9, 5, 3)
    back = read_pseudo_labels(path)
    assert set(back) == set(labels)
    for k in labels:
        assert np.array_equal(back[k], labels[k])  # repr floats: exact
    write_pseudo_labels(tmp_path / "again.json", labels)
    assert (tmp_path / "again.json").read_bytes() == path.read_bytes()


def test_bad_labels_are_clear_errors(tmp_path):
    times = timestamps_at_fps(dt.datetime(2019, 1, 1), 10, 30)
    with pytest.raises(ForceoptError, match=r"shape \(9, 5, 3\)"):
        write_pseudo_labels(tmp_path / "p.json", {times: np.zeros((10, 5, 3))})
    with pytest.raises(ForceoptError, match="non-finite"):
        write_pseudo_labels(tmp_path / "p.json", {times: np.full((9, 5, 3), np.nan)})
    assert not (tmp_path / "p.json").exists()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"__".join(times): [[[0.0] * 3] * 5] * 8}))
    with pytest.raises(ForceoptError, match="bad.json.*shape"):
        read_pseudo_labels(bad)
    bad.write_text("{")
    with pytest.raises(ForceoptError, match="malformed JSON in .*bad.json.*line 1 column 2"):
        read_pseudo_labels(bad)
    with pytest.raises(ForceoptError, match="missing pseudo-label file"):
        read_pseudo_labels(tmp_path / "nope.json")
