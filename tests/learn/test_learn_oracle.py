"""The perception oracle (true keypoints in place of image features), the LR schedule, early stopping."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from forceopt.errors import ForceoptError
from learn import training as T
from learn.config import BackboneConfig, TrainConfig, preset
from learn.features import batch_features
from learn.losses import project_keypoints


def test_the_oracle_feeds_the_true_keypoints_of_every_frame():
    cfg = preset("tiny", "gt-cp")
    cfg = cfg.replace(backbone=dataclasses.replace(cfg.backbone, name="oracle"))
    ctx = T.build(cfg, None, progress=False)
    assert ctx.table.shape[1:] == (30, 1, 1) and ctx.model.feature_mean.shape == (30, 1, 1)
    from learn.data import collate

    batch = collate([ctx.dataset[i] for i in range(4)])
    f = batch_features(ctx.backbone, ctx.table, batch).reshape(4, batch.keypoints_px.shape[1], 10, 3)
    wh = torch.tensor([1920.0, 1080.0], dtype=torch.float64)
    assert torch.allclose(f[..., :2].double(), batch.keypoints_px / wh, atol=1e-6)  # float32 table
    assert torch.equal(f[..., 2].bool(), batch.visible)
    pred = ctx.model(batch, f.reshape(4, -1, 30, 1, 1), ctx.sim)
    assert pred.states.shape == (4, batch.keypoints_px.shape[1], 13) and pred.ok.all()


def test_the_oracle_has_no_frames_to_run():
    with pytest.raises(ForceoptError, match="oracle"):
        BackboneConfig(name="oracle", cache=False)


def test_the_cosine_schedule_is_a_function_of_the_epoch():
    t = TrainConfig(epochs=10, lr=1e-3, lr_schedule="cosine", lr_min_factor=0.1)
    assert t.lr_at(0) == pytest.approx(1e-3)
    assert t.lr_at(5) == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5))
    assert all(t.lr_at(e + 1) < t.lr_at(e) for e in range(9))
    assert t.lr_at(10) == pytest.approx(1e-4)
    assert TrainConfig(lr=2e-3).lr_at(7) == 2e-3
    with pytest.raises(ForceoptError, match="lr_schedule"):
        TrainConfig(lr_schedule="step")


def test_early_stopping_counts_evaluations_without_improvement():
    rows = [{"epoch": e + 1, "val_kp_px": v} for e, v in enumerate([50.0, 40.0, 41.0, 42.0])]
    assert not T._stale(rows, 0, "gt-cp")
    assert not T._stale(rows[:3], 2, "gt-cp")  # one evaluation since the best
    assert T._stale(rows, 2, "gt-cp")  # two since 40
    assert not T._stale(rows + [{"epoch": 5, "val_kp_px": 39.0}], 2, "gt-cp")
    assert not T._stale([{"epoch": 1, "train_loss": 1.0}] * 5, 2, "gt-cp")  # no evaluation yet


def test_the_decoder_can_see_the_simulated_keypoints_in_the_image():
    from forceopt.geometry.camera import Camera
    from learn.model import ForceModel

    cfg = preset("tiny", "gt-cp")
    cfg = cfg.replace(model=dataclasses.replace(cfg.model, decoder_keypoints=True))
    with pytest.raises(ForceoptError, match="camera"):
        ForceModel(cfg.model, 512, 49)
    ctx = T.build(cfg, None, progress=False)
    from learn.data import collate

    batch = collate([ctx.train[i] for i in range(3)])
    seen = ctx.model._keypoints_in_image(batch.state0, batch, ctx.sim.objects)
    wh = torch.tensor([1920.0, 1080.0], dtype=torch.float64)
    px = project_keypoints(batch.state0[:, None], ctx.sim.objects.keypoints[batch.object_index], ctx.camera)[:, 0]
    assert seen.shape == (3, 20) and isinstance(ctx.model.camera, Camera)
    assert torch.equal(seen, (px / wh).flatten(1))
    # frame 0's state is the annotated pose: its keypoints land on frame 0's annotations (their noise)
    vis = batch.visible[:, 0]
    assert float((px - batch.keypoints_px[:, 0]).norm(dim=-1)[vis].median()) < 20
    assert ctx.model.decoder.state[0].in_features == 13 + 15 + 20
