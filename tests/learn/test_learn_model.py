"""The model of every mode on a mixed-object batch, the simulator layer's gradients, the output heads."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from learn.config import MODES, SimLayerConfig, preset
from learn.losses import compute_loss
from learn.model import ForceModel
from learn.parts import cone_forces, soft_surface
from learn.simulate import SimLayer


def _model(mode, train_ds=None, **model_kw):
    """The tiny model of ``mode``; with ``train_ds``, its contact tower's prior is that split's mean."""
    cfg = preset("tiny", mode)
    cfg = cfg.replace(model=dataclasses.replace(cfg.model, **model_kw))
    torch.manual_seed(0)
    model = ForceModel(cfg.model, 512, 49)
    if train_ds is not None:
        from learn.baselines import train_mean_contacts

        means = train_mean_contacts(train_ds)
        model.set_contact_prior(torch.tensor(np.stack([means[n] for n in train_ds.objects.names])))
    return cfg, model


def _grads(model, prefix):
    gs = [p.grad for n, p in model.named_parameters() if n.startswith(prefix)]
    return [g for g in gs if g is not None and g.abs().sum() > 0]


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_takes_one_step_on_a_mixed_object_batch(mode, train_ds, train_table, mixed_batch):
    cfg, model = _model(mode, train_ds)
    if mode == "init-pose":
        model.init_head.set_stats(mixed_batch.state0)
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    b = mixed_batch.with_(has_pseudo=torch.ones(len(mixed_batch), dtype=torch.bool),
                          pseudo_forces=mixed_batch.gt_forces)
    pred = model(b, train_table[b.frame_index].float(), sim)
    terms = compute_loss(pred, b, train_ds.objects, train_ds.reader.config.camera, mode, cfg.loss)
    assert torch.isfinite(terms.total) and terms.n_used == 4 and terms.n_dropped == 0
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    terms.total.backward()
    opt.step()
    # the default wrench head's last layer starts at zero, so the layers below it move from step 2
    opt.zero_grad()
    pred = model(b, train_table[b.frame_index].float(), sim)
    compute_loss(pred, b, train_ds.objects, train_ds.reader.config.camera, mode, cfg.loss).total.backward()
    opt.step()
    changed = {n.split(".")[0] for n, p in model.named_parameters() if not torch.equal(before[n], p)}
    expect = {"joint": {"cp_tower", "force_tower", "decoder"}, "separate": {"cp_tower", "force_tower", "decoder"},
              "gt-cp": {"force_tower", "decoder"}, "cp-only": {"cp_tower"}, "regress": {"force_tower", "regressor"},
              "init-pose": {"force_tower", "decoder", "init_head"}}[mode]
    assert changed == expect
    if pred.forces is not None:
        assert pred.forces.shape == (4, 9, 5, 3) and pred.states.shape == (4, 10, 13)


def test_joint_sends_the_keypoint_loss_into_the_contact_tower_and_separate_does_not(train_ds, train_table, mixed_batch):
    for mode, flows in (("joint", True), ("separate", False)):
        cfg, model = _model(mode, train_ds)
        model.train()
        sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
        pred = model(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
        loss = compute_loss(pred, mixed_batch, train_ds.objects, train_ds.reader.config.camera, "gt-cp", cfg.loss)
        loss.total.backward()  # L_kp alone
        assert bool(_grads(model, "cp_tower")) == flows, mode


def test_nonfinite_clip_is_dropped_and_counted(train_ds, train_table, mixed_batch):
    cfg, model = _model("gt-cp")
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    s0 = mixed_batch.state0.clone()
    s0[1, 7] = float("inf")
    b = mixed_batch.with_(state0=s0)
    pred = model(b, train_table[b.frame_index].float(), sim)
    assert pred.ok.tolist() == [True, False, True, True]
    terms = compute_loss(pred, b, train_ds.objects, train_ds.reader.config.camera, "gt-cp", cfg.loss)
    assert terms.n_dropped == 1 and terms.n_used == 3 and torch.isfinite(terms.total)
    terms.total.backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_exact_and_central_gradients_of_the_loss_agree_on_two_clips(train_ds, train_table, mixed_batch):
    """The model's loss gradient w.r.t. every parameter: exact replica vs central FD-PyBullet (the paper's)."""
    b = mixed_batch.select([0, 2])
    grads = {}
    for grad in ("exact", "central"):
        cfg, model = _model("joint", train_ds)
        model.eval()  # no dropout in tiny anyway; the same network for both
        sim = SimLayer(SimLayerConfig(grad=grad, h_force=1e-3, h_contact=1e-3, h_state=1e-4),
                       train_ds.objects, train_ds.reader.config.sim)
        pred = model(b, train_table[b.frame_index].float(), sim)
        compute_loss(pred, b, train_ds.objects, train_ds.reader.config.camera, "joint", cfg.loss).total.backward()
        grads[grad] = torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])
    e, c = grads["exact"].double(), grads["central"].double()
    rel = float((e - c).norm() / e.norm())
    assert rel < 1e-3, rel


def test_cone_head_pushes_inside_the_cone_and_soft_contacts_lie_near_the_surface(train_ds):
    g = torch.Generator().manual_seed(0)
    raw = torch.randn(64, 5, 3, generator=g, dtype=torch.float64) * 3
    n = torch.nn.functional.normalize(torch.randn(64, 5, 3, generator=g, dtype=torch.float64), dim=-1)
    f = cone_forces(raw, n, 0.8)
    fn = (f * n).sum(-1)
    ft = (f - fn[..., None] * n).norm(dim=-1)
    assert (fn >= 0).all() and (ft <= 0.8 * fn + 1e-12).all()
    obj = train_ds.objects
    r = obj.radius[1]
    pts = torch.randn(1, 5, 3, generator=g, dtype=torch.float64) * 0.5
    p, nrm = soft_surface(pts, obj.surface_points[1:2] / r, obj.surface_normals[1:2], 0.02)
    from forceopt.objects.surface import closest_surface_points

    d = closest_surface_points(obj.objects[1], (p[0] * r).numpy()).distances
    assert d.max() < 0.02 * float(r), d
    assert torch.allclose(nrm.norm(dim=-1), torch.ones(1, 5, dtype=torch.float64))


def test_an_untrained_contact_tower_predicts_the_mean_contacts():
    """contact_prior mean: the tower is a residual on the train split's mean contacts of the object."""
    from learn import training as T
    from learn.baselines import mean_contacts
    from learn.data import collate

    cfg = preset("tiny", "joint")
    ctx = T.build(cfg.replace(model=dataclasses.replace(cfg.model, contact_prior="mean")), None, progress=False)
    batch = collate([ctx.train[i] for i in (0, 40)])
    with torch.no_grad():
        pred = ctx.model(batch, T.batch_features(ctx.backbone, ctx.train_table, batch), ctx.sim)
    mean = mean_contacts(ctx.train_contacts, batch, ctx.sim.objects)
    assert torch.allclose(pred.contacts, mean, rtol=0, atol=1e-12)  # m; r·(mean/r) rounds
    assert len(set(batch.object_index.tolist())) == 2
