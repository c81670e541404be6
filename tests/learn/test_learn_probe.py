"""The linear probe's parts: consecutive-frame motion targets and the ridge R² it reports."""

from __future__ import annotations

import numpy as np

from learn.data import ClipDataset
from learn.probe import _motion_pairs, _ridge_r2


def test_motion_pairs_are_consecutive_frames_with_their_motion():
    ds = ClipDataset(None, "train", load_frames=False)
    pairs, targets = _motion_pairs(ds)
    assert targets.shape == (len(pairs), 6) and np.isfinite(targets).all()
    s = ds.sequences[0]
    assert pairs[0] == (ds.reader.frame_path(s.frames[0]), ds.reader.frame_path(s.frames[1]))
    assert np.allclose(targets[0, :3], s.poses[1, :3] - s.poses[0, :3])
    assert len({a for a, _ in pairs}) == len(pairs)  # each frame starts one pair


def test_ridge_r2_finds_a_linear_target_and_not_noise():
    rng = np.random.default_rng(0)
    X = {s: rng.normal(size=(n, 40)) for s, n in (("train", 80), ("val", 40), ("test", 40))}
    W = rng.normal(size=(40, 3))
    assert _ridge_r2(X, {s: x @ W for s, x in X.items()})["r2_test"] > 0.95
    assert _ridge_r2(X, {s: rng.normal(size=(len(x), 3)) for s, x in X.items()})["r2_test"] < 0.1
