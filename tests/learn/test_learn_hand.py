"""What the contact tower sees: the frames' features (not their differences), the annotated fingertips,
the mean-contact prior; and the torque prior of the wrench head."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from learn import baselines as bl
from learn.backbone import FINGERTIP_CHANNELS, Backbone, fingertip_table
from learn.config import BackboneConfig, LossConfig, preset
from learn.losses import compute_loss, torque_prior, wrench_smoothness
from learn.model import ForceModel
from learn.simulate import SimLayer


def test_the_fingertip_table_is_the_annotations_of_each_frame(train_ds):
    table = fingertip_table(train_ds)
    assert table.shape == (len(train_ds.frame_paths), FINGERTIP_CHANNELS, 1, 1)
    s, rows = train_ds.sequences[0], train_ds._frame_rows[0]
    ft = table[rows, :, 0, 0].numpy().reshape(len(rows), 5, 3)
    vis = np.isfinite(s.fingertips_px).all(-1)
    assert vis.any() and np.array_equal(ft[..., 2], vis.astype(np.float32))
    np.testing.assert_allclose(ft[vis][:, :2] * [1920.0, 1080.0], s.fingertips_px[vis], rtol=1e-6)
    assert (ft[~vis][:, :2] == 0).all()


def test_fingertips_append_to_a_one_by_one_feature_only():
    assert Backbone(BackboneConfig(name="oracle", fingertips=True)).channels == 30 + FINGERTIP_CHANNELS
    assert Backbone(BackboneConfig(name="moments", fingertips=True)).channels == 10 + FINGERTIP_CHANNELS
    with pytest.raises(Exception, match="fingertips"):
        BackboneConfig(name="resnet18", fingertips=True)


def test_with_motion_channels_the_contact_tower_reads_the_features_themselves(train_table, mixed_batch):
    cfg = preset("tiny", "joint")
    torch.manual_seed(0)
    model = ForceModel(dataclasses.replace(cfg.model, motion="only"), 512, 49)
    model.set_feature_stats(train_table[:200])
    assert model.cp_tower["encoder"].frame.conv.in_channels == 512
    assert model.force_tower["encoder"].frame.conv.in_channels == 2 * 512
    feats = train_table[mixed_batch.frame_index].float()
    pose0 = mixed_batch.state0[:, :7]
    model.eval()
    (cp, _, _), (force, _, _) = model.encode(feats, pose0)
    (cp2, _, _), (force2, _, _) = model.encode(feats + 0.5, pose0)
    # a constant offset moves where things are, not how they move
    assert not torch.allclose(cp, cp2) and torch.allclose(force, force2, atol=1e-5)


@pytest.mark.parametrize("residual", [True, False])
def test_the_mean_contact_prior_starts_at_the_mean_contacts(residual, train_ds, train_table, mixed_batch):
    cfg = preset("tiny", "joint")
    torch.manual_seed(0)
    model = ForceModel(dataclasses.replace(cfg.model, contact_prior="mean", contact_residual=residual), 512, 49)
    assert hasattr(model, "cp_tower") == residual  # without a residual there is no tower to train
    mean = torch.randn(len(train_ds.objects.names), 5, 3, dtype=torch.float64) * 0.01
    model.set_contact_prior(mean)
    model.set_feature_stats(train_table[:200])
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    pred = model(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
    # (c / r + 0) · r: two roundings of float64
    torch.testing.assert_close(pred.contacts, mean[mixed_batch.object_index], rtol=4 * 2.0 ** -52, atol=0.0)
    with pytest.raises(Exception, match="contact_residual"):
        dataclasses.replace(cfg.model, contact_residual=False)


def test_the_torque_prior_adds_the_mean_squared_torque_in_units_of_the_weight_times_the_radius(
        train_ds, train_table, mixed_batch):
    cfg = preset("tiny", "gt-cp")
    torch.manual_seed(0)
    model = ForceModel(cfg.model, 512, 49)
    model.set_feature_stats(train_table[:200])
    with torch.no_grad():  # a non-zero torque residual
        model.decoder.head[-1].bias.copy_(torch.tensor([0.0, 0.0, 0.0, 0.03, -0.02, 0.01]))
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    pred = model(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
    objects, g = train_ds.objects, 9.81
    plain = compute_loss(pred, mixed_batch, objects, train_ds.reader.config.camera, "gt-cp", LossConfig(), g)
    w = 0.5
    with_prior = compute_loss(pred, mixed_batch, objects, train_ds.reader.config.camera, "gt-cp",
                              LossConfig(torque_prior=w), g)
    scale = objects.mass[mixed_batch.object_index] * g * objects.radius[mixed_batch.object_index]
    expect = ((pred.wrenches.detach()[..., 3:] / scale[:, None, None]) ** 2).sum(-1).mean(-1).mean()
    assert float(expect) > 1e-5
    assert float((with_prior.total - plain.total).detach()) == pytest.approx(w * float(expect), rel=1e-9)
    # the static hold asks for no torque: the prior is zero there
    model0 = ForceModel(cfg.model, 512, 49)
    model0.set_feature_stats(train_table[:200])
    pred0 = model0(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
    assert float(torque_prior(pred0.wrenches.detach(), objects, mixed_batch, g).abs().max()) == 0.0
    forces, _, _ = bl.static_hold(mixed_batch, objects, sim)
    assert torch.equal(pred0.forces.detach(), forces)
    with pytest.raises(Exception, match="torque_prior"):
        LossConfig(torque_prior=-1.0)


def test_the_wrench_smoothness_prior_adds_the_mean_squared_change_of_the_net_wrench(train_ds, mixed_batch):
    objects, g = train_ds.objects, 9.81
    b = len(mixed_batch.ids)
    m = objects.mass[mixed_batch.object_index] * g
    r = objects.radius[mixed_batch.object_index]
    t = torch.arange(4, dtype=torch.float64)
    w = torch.zeros(b, 4, 6, dtype=torch.float64)
    w[..., :3] = -m[:, None, None] * torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)  # a constant hold
    assert float(wrench_smoothness(w, objects, mixed_batch, g).abs().max()) == 0.0
    # a force ramping by 0.02 m|g| and a torque alternating by ±0.01 m|g|r per frame
    w[..., 0] += 0.02 * m[:, None] * t
    w[..., 4] += 0.01 * (m * r)[:, None] * (-1.0) ** t
    expect = torch.full((b,), 0.02 ** 2 + 0.02 ** 2, dtype=torch.float64)  # Δτ = ±0.02 m|g|r
    torch.testing.assert_close(wrench_smoothness(w, objects, mixed_batch, g), expect, rtol=1e-12, atol=0.0)
    with pytest.raises(Exception, match="wrench_smooth"):
        LossConfig(wrench_smooth=float("nan"))


def _trained_looking(model_cfg, train_table) -> ForceModel:
    """A seeded tiny model whose head's last layer is drawn, not zero: every output of it moves (an
    untrained head is the static hold)."""
    torch.manual_seed(0)
    model = ForceModel(model_cfg, 512, 49)
    model.set_feature_stats(train_table[:200])
    with torch.no_grad():
        model.decoder.head[-1].weight.normal_(0.0, 0.1)
    return model


def test_the_wrench_smoothness_weight_adds_to_the_kp_loss(train_ds, train_table, mixed_batch):
    cfg = preset("tiny", "gt-cp")
    model = _trained_looking(cfg.model, train_table)  # the wrench changes from frame to frame
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    pred = model(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
    objects, g, cam = train_ds.objects, 9.81, train_ds.reader.config.camera
    plain = compute_loss(pred, mixed_batch, objects, cam, "gt-cp", LossConfig(), g)
    smooth = compute_loss(pred, mixed_batch, objects, cam, "gt-cp", LossConfig(wrench_smooth=2.0), g)
    expect = wrench_smoothness(pred.wrenches.detach(), objects, mixed_batch, g)[pred.ok].mean()
    assert float(expect) > 1e-8
    assert float((smooth.total - plain.total).detach()) == pytest.approx(2.0 * float(expect), rel=1e-9)


def test_the_fingertip_prior_starts_at_the_contacts_fitted_to_the_first_frames_fingertips(train_ds, train_table):
    from forceopt.annotate.contacts import fingertips_px_to_contacts
    from learn.data import ClipDataset, collate

    ds = ClipDataset(None, "train", preset("tiny").data, objects=train_ds.objects, load_frames=False)
    ds.fit_fingertip_contacts()
    items = list(range(min(4, len(ds))))
    batch = collate([ds[i] for i in items])
    s = ds.sequences[0]
    fit = fingertips_px_to_contacts(s.object, ds.reader.config.camera, s.poses[:3], s.fingertips_px[:3])
    assert fit.solved.any()
    torch.testing.assert_close(batch.fingertip_contacts[0][torch.tensor(fit.solved)],
                               torch.tensor(fit.contacts[fit.solved]), rtol=0.0, atol=0.0)
    cfg = preset("tiny", "joint")
    torch.manual_seed(0)
    model = ForceModel(dataclasses.replace(cfg.model, contact_prior="fingertips"), 512, 49)
    mean = torch.randn(len(train_ds.objects.names), 5, 3, dtype=torch.float64) * 0.01
    model.set_contact_prior(mean)
    model.set_feature_stats(train_table[:200])
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    feats = train_table[batch.frame_index].float()  # the same split: the same frame table
    pred = model(batch, feats, sim)
    expect = torch.where(torch.isfinite(batch.fingertip_contacts), batch.fingertip_contacts,
                         mean[batch.object_index])
    torch.testing.assert_close(pred.contacts, expect, rtol=4 * 2.0 ** -52, atol=0.0)
    with pytest.raises(Exception, match="fingertip contacts"):
        model(batch.with_(fingertip_contacts=None), feats, sim)



def test_without_decoder_contacts_the_wrench_does_not_depend_on_where_the_fingers_are(train_ds, train_table,
                                                                                      mixed_batch):
    cfg = preset("tiny", "gt-cp")
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    feats = train_table[mixed_batch.frame_index].float()
    moved = mixed_batch.with_(contacts=mixed_batch.contacts * 0.9)
    for reads in (True, False):
        model = _trained_looking(dataclasses.replace(cfg.model, decoder_contacts=reads), train_table)
        assert model.decoder.state[0].in_features == 13 + (15 if reads else 0)
        model.eval()
        w0 = model(mixed_batch, feats, sim).wrenches[:, 0]
        w1 = model(moved, feats, sim).wrenches[:, 0]
        assert torch.equal(w0, w1) != reads


def test_unseen_fingers_come_from_the_nearest_other_train_grasp(train_ds):
    from learn.data import ClipDataset

    ds = ClipDataset(None, "train", preset("tiny").data, objects=train_ds.objects, load_frames=False)
    ds.fit_fingertip_contacts()
    raw = {k: v.copy() for k, v in ds._fingertip_contacts.items()}
    grasps = ds.grasps()
    ds.complete_fingertip_contacts(grasps)
    for (si, rev), c in ds._fingertip_contacts.items():
        s, before = ds.sequences[si], raw[(si, rev)]
        seen = np.isfinite(before).all(-1)
        assert np.array_equal(c[seen], before[seen])  # a fitted finger stays
        others = [g for ind, g in grasps[s.object.name] if ind != int(s.meta["clip_ind"])]
        if not others:
            assert np.array_equal(np.isnan(c), np.isnan(before))  # nothing to complete from
            continue
        # the unseen fingers are one other recording's, the nearest on the seen fingers
        d = [np.linalg.norm(g[seen] - before[seen], axis=-1).mean() if seen.any() else 0.0 for g in others]
        match = [g for g, di in zip(others, d) if np.array_equal(c[~seen], g[~seen])]
        assert match and (not seen.any() or min(d) == min(
            np.linalg.norm(g[seen] - before[seen], axis=-1).mean() for g in match))


def test_fitted_fingertip_contacts_come_back_from_the_cache_unchanged(train_ds, tmp_path, monkeypatch):
    import forceopt.annotate.contacts as fitter
    from learn.data import ClipDataset

    ds = ClipDataset(None, "val", preset("tiny").data, objects=train_ds.objects, load_frames=False)
    ds.fit_fingertip_contacts(cache=tmp_path)
    fitted = {k: v.copy() for k, v in ds._fingertip_contacts.items()}
    assert any(np.isfinite(v).any() for v in fitted.values())
    files = list((tmp_path / "fingertip_contacts").iterdir())
    assert len(files) == 1

    def refuse(*a, **k):
        raise AssertionError("refitted a cached clip")

    monkeypatch.setattr(fitter, "fingertips_px_to_contacts", refuse)
    ds.fit_fingertip_contacts(cache=tmp_path)
    assert ds._fingertip_contacts.keys() == fitted.keys()
    for k, v in fitted.items():
        assert np.array_equal(ds._fingertip_contacts[k], v, equal_nan=True)
    files[0].write_bytes(b"not an npz")  # a corrupt cache is refitted, not trusted
    with pytest.raises(AssertionError, match="refitted"):
        ds.fit_fingertip_contacts(cache=tmp_path)


def test_without_a_torque_residual_the_head_asks_for_the_static_holds_torque(train_ds, train_table, mixed_batch):
    from learn.model import static_hold_wrench

    cfg = preset("tiny", "gt-cp")
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    feats = train_table[mixed_batch.frame_index].float()
    hold = static_hold_wrench(sim, mixed_batch.object_index)[:, None]
    for learns in (True, False):
        model = _trained_looking(dataclasses.replace(cfg.model, torque_residual=learns), train_table)
        model.eval()
        w = model(mixed_batch, feats, sim).wrenches.detach()
        assert not torch.equal(w[..., :3], hold[..., :3].expand_as(w[..., :3]))  # the force is learned
        assert torch.equal(w[..., 3:], hold[..., 3:].expand_as(w[..., 3:])) != learns
    with pytest.raises(Exception, match="torque_residual"):
        dataclasses.replace(cfg.model, force_head="paper", torque_residual=False)


def test_a_force_plane_keeps_the_learned_force_out_of_the_depth(train_ds, train_table, mixed_batch):
    from learn.model import static_hold_wrench

    cfg = preset("tiny", "gt-cp")
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    feats = train_table[mixed_batch.frame_index].float()
    hold = static_hold_wrench(sim, mixed_batch.object_index)[:, None, :3]
    eps = torch.finfo(torch.float64).eps
    for plane in ("free", "ray", "image"):
        model = _trained_looking(dataclasses.replace(cfg.model, force_plane=plane), train_table)
        model.eval()
        pred = model(mixed_batch, feats, sim)
        residual = pred.wrenches.detach()[..., :3] - hold  # (B, T-1, 3) N world = camera frame
        ray = torch.nn.functional.normalize(pred.states.detach()[:, :-1, :3].double(), dim=-1)  # at each frame
        axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        size = residual.norm(dim=-1)
        assert size.min() > 0  # the force is learned in every plane
        # a projection's rounding is a few ulps of the force; unconstrained it is a fair share of the residual
        tol = 64 * eps * (size + hold.norm(dim=-1))
        off_ray = bool(((residual * ray).sum(-1).abs() <= tol).all())
        off_axis = bool(((residual * axis).sum(-1).abs() <= tol).all())
        assert (off_ray, off_axis) == {"free": (False, False), "ray": (True, False), "image": (False, True)}[plane]
    with pytest.raises(Exception, match="force_plane"):
        dataclasses.replace(cfg.model, force_head="paper", force_plane="ray")
    with pytest.raises(Exception, match="force_plane"):
        dataclasses.replace(cfg.model, force_plane="depth")


def test_the_distance_kp_loss_is_the_mean_keypoint_distance_over_visible_keypoints():
    from learn.losses import kp_loss

    g = torch.Generator().manual_seed(0)
    target = torch.rand(3, 4, 6, 2, generator=g, dtype=torch.float64) * 1000
    px = target + torch.randn(3, 4, 6, 2, generator=g, dtype=torch.float64) * 5
    visible = torch.rand(3, 4, 6, generator=g) > 0.3
    px[0, 2, 1] = target[0, 2, 1]  # a perfect keypoint: the floor keeps its gradient finite
    px.requires_grad_(True)
    got = kp_loss(px, target, visible, "distance")
    dist = (px - target).detach()[:, 1:].norm(dim=-1)  # frame 0 is given and does not count
    vis = visible[:, 1:]
    want = (dist * vis).flatten(1).sum(-1) / vis.flatten(1).sum(-1) / 1920
    # the floor (1e-3 px) moves each distance by at most 1e-3 px
    assert torch.allclose(got.detach(), want, rtol=0, atol=1e-3 / 1920)
    got.sum().backward()
    assert torch.isfinite(px.grad).all() and px.grad[:, 0].abs().max() == 0
    # linear in the error (the squared loss is quadratic): a clip twice as far off weighs twice, not 4×
    g_far = kp_loss(target[:1, :2] + torch.tensor([20.0, 0.0], dtype=torch.float64), target[:1, :2],
                    torch.ones(1, 2, 6, dtype=torch.bool), "distance")
    g_near = kp_loss(target[:1, :2] + torch.tensor([10.0, 0.0], dtype=torch.float64), target[:1, :2],
                     torch.ones(1, 2, 6, dtype=torch.bool), "distance")
    assert torch.allclose(g_far, 2 * g_near, rtol=1e-6)
