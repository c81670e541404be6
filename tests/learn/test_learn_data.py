"""Config strictness, the dataset's typed batch, and bad-input messages."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from forceopt.data.default import default_data_root
from forceopt.data.pseudo_labels import write_pseudo_labels
from forceopt.errors import ForceoptError
from learn.config import MODES, LearnConfig, preset
from learn.data import ClipDataset, DataConfig, collate, color_jitter


def test_config_round_trips_and_rejects_unknown_keys():
    cfg = preset("tiny", "regress")
    assert LearnConfig.from_dict(cfg.to_dict()) == cfg
    d = cfg.to_dict()
    d["model"]["widht"] = 3
    with pytest.raises(ForceoptError, match="unknown keys.*widht"):
        LearnConfig.from_dict(d)
    with pytest.raises(ForceoptError, match="mode: unknown value 'jiont'"):
        preset("tiny", "jiont")
    with pytest.raises(ForceoptError, match="preset: unknown value 'huge'"):
        preset("huge")
    assert {preset("paper", m).model.contacts for m in MODES} == {"gt", "tower"}


def test_batch_has_no_nan_and_masks_invisible_keypoints(train_ds, mixed_batch):
    b = mixed_batch
    assert set(b.object_index.tolist()) == {0, 1}
    for t in (b.keypoints_px, b.state0, b.contacts, b.gt_forces, b.poses):
        assert torch.isfinite(t).all()
    assert (~b.visible).any() and (b.keypoints_px[~b.visible] == 0).all()
    s = train_ds.sequences[0]
    assert np.isnan(s.keypoints_px[~s.visible]).all()  # the reader's NaN became 0 + mask
    assert b.has_gt.all() and b.gt_forces.shape == (4, 9, 5, 3)
    assert b.frames is None and b.frame_index.shape == (4, 10)


def test_reversed_clips_play_backwards_without_forces(train_ds):
    ds = ClipDataset(None, "train", DataConfig(reverse=True), objects=train_ds.objects, load_frames=False)
    assert len(ds) == 2 * len(train_ds)
    fwd, rev = ds[0], ds[len(train_ds)]
    assert torch.equal(rev["frame_index"], fwd["frame_index"].flip(0))
    assert torch.allclose(rev["state0"][:7], fwd["poses"][-1])
    assert not rev["has_gt"] and fwd["has_gt"]


def test_pseudo_labels_join_by_timestamps(tmp_path, train_ds):
    s = train_ds.sequences[3]
    f = np.random.default_rng(0).normal(size=(9, 5, 3))
    write_pseudo_labels(tmp_path / "pl.json", {tuple(s.timestamps): f})
    ds = ClipDataset(None, "train", pseudo_labels=tmp_path / "pl.json", objects=train_ds.objects, load_frames=False)
    assert ds[3]["has_pseudo"] and torch.allclose(ds[3]["pseudo_forces"], torch.tensor(f))
    assert not ds[2]["has_pseudo"]
    with pytest.raises(ForceoptError, match="forceopt fit --split train"):
        ClipDataset(None, "train", pseudo_labels=tmp_path / "missing.json", load_frames=False)


def test_pseudo_labels_filtered_by_their_fit_verdict(tmp_path, train_ds):
    from forceopt.data.pseudo_labels import SEPARATOR, write_pseudo_label_verdicts
    from learn.config import DataConfig

    a, b = train_ds.sequences[3], train_ds.sequences[4]
    f = np.random.default_rng(0).normal(size=(9, 5, 3))
    path = tmp_path / "pl.json"
    write_pseudo_labels(path, {tuple(a.timestamps): f, tuple(b.timestamps): f})
    with pytest.raises(ForceoptError, match="no verdicts beside it"):
        ClipDataset(None, "train", DataConfig(pseudo_verdicts=("ok",)), objects=train_ds.objects,
                    pseudo_labels=path, load_frames=False)
    write_pseudo_label_verdicts(path, {SEPARATOR.join(a.timestamps): "ok", SEPARATOR.join(b.timestamps): "suspect"})
    ok = ClipDataset(None, "train", DataConfig(pseudo_verdicts=("ok",)), objects=train_ds.objects,
                     pseudo_labels=path, load_frames=False)
    assert ok[3]["has_pseudo"] and not ok[4]["has_pseudo"]
    both = ClipDataset(None, "train", DataConfig(pseudo_verdicts=("ok", "suspect")), objects=train_ds.objects,
                       pseudo_labels=path, load_frames=False)
    assert both[3]["has_pseudo"] and both[4]["has_pseudo"]
    with pytest.raises(ForceoptError, match="unknown verdict"):
        DataConfig(pseudo_verdicts=("great",))


def test_dataset_without_frames_is_one_line_error(tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(default_data_root(), root)
    shutil.rmtree(root / "images")
    with pytest.raises(ForceoptError, match="frame image .* does not exist") as e:
        ClipDataset(root, "train")
    assert "\n" not in str(e.value)


def test_jitter_changes_each_frame_differently(train_ds):
    x = collate([ClipDataset(None, "train", objects=train_ds.objects)[0]]).frames
    torch.manual_seed(0)
    y = color_jitter(x, 0.05)
    assert y.shape == x.shape and not torch.equal(x, y)
    ratio = (y.mean((2, 3, 4)) / x.mean((2, 3, 4)))[0]
    assert ratio.std() > 1e-4  # frames got different draws
    assert (y - x).abs().max() < 0.3


def test_clips_with_uneven_time_stamps_are_skipped_with_a_warning(tmp_path_factory):
    """The simulator steps every frame by 1/fps: a clip across a dropped frame is left out, said once."""
    import warnings

    from learn.config import preset
    from learn.data import ClipDataset
    from tests.data.test_cli_timing import gap_dataset

    root = gap_dataset.__wrapped__(tmp_path_factory)[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = ClipDataset(root, "test", preset("tiny").data, load_frames=False)
    said = [str(w.message) for w in caught if "not evenly spaced" in str(w.message)]
    assert len(said) == 1, said
    whole = ClipDataset(None, "test", preset("tiny").data, load_frames=False)
    # only the clips whose window spans the gap (at most one per start frame before it)
    assert 0 < len(whole) - len(ds) <= preset("tiny").data.clip_length
    assert all(s.id not in ds.reader.uneven_sequences() for s in ds.sequences)
