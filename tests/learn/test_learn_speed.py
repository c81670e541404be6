"""The fast path computes what the plain one did.

``reference_forward`` is ``ForceModel.forward`` as it was before the speed work (commit 28154fa): each
tower's own 1×1 conv, the CP tower's LSTM, then the force tower's LSTM, one after the other. The model
now stacks the towers' convs into one; these tests hold it to the reference's outputs and gradients, at
the tiny and at the paper's widths.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from forceopt.errors import ForceoptError
from learn.baselines import train_mean_contacts
from learn.config import preset
from learn.losses import compute_loss
from learn.model import ForceModel, Prediction
from learn.simulate import SimLayer, sanitize_state


def _old_encoder(enc, feats, pose0):
    b, t = feats.shape[:2]
    x = enc.frame.conv(feats.flatten(0, 1).float())
    x = enc.frame.drop(F.leaky_relu(x, 0.01)).reshape(b, t, -1)
    e0 = enc.init(pose0.float())[:, None].expand(-1, x.shape[1], -1)
    out, (h, c) = enc.lstm(torch.cat([x, e0], -1))
    return out, (h[-1], c[-1])


def reference_forward(model: ForceModel, batch, features, sim) -> Prediction:
    """The forward pass of commit 28154fa (joint-type modes: contacts from the tower, decoder forces)."""
    cfg, objects = model.cfg, sim.objects
    assert cfg.contacts == "tower" and cfg.forces == "decoder"
    if cfg.feature_norm:
        features = (features.float() - model.feature_mean) / model.feature_std
    state0, ok0 = sanitize_state(model.initial_state(batch, objects))
    pose0 = state0[:, :7]
    out, _ = _old_encoder(model.cp_tower["encoder"], features, pose0)
    r = objects.radius[batch.object_index][:, None, None]
    contacts_pred, normals = model.predict_contacts(out[:, -1], batch, objects)  # today's contact head
    use_gt = cfg.coupling == "detached" and model.training
    contacts = batch.contacts if use_gt else contacts_pred
    if use_gt:
        normals = None
    if cfg.force_head != "paper" and normals is None:  # the heads are today's (the reference is the towers')
        normals = batch.contact_normals if contacts is batch.contacts else \
            model._normals_at(contacts.detach(), batch, objects)
    enc, hc = _old_encoder(model.force_tower["encoder"], features, pose0)
    state, states, forces, ok, dual = state0, [state0], [], ok0, None
    for t in range(features.shape[1] - 1):
        raw, hc = model.decoder(state, contacts / r, enc[:, t + 1], hc)
        f, _, dual = model._forces(raw, state, contacts, normals, batch, sim, dual)
        state, ok_t = sim.step(batch.object_index, state, f, contacts)
        ok = ok & ok_t
        forces.append(f)
        states.append(state)
    return Prediction(contacts_pred, contacts, torch.stack(forces, 1), torch.stack(states, 1), ok, state0)


def _main_recur(enc, x, *weights):
    lstm = enc.lstm
    h0 = x.new_zeros(lstm.num_layers, x.shape[0], lstm.hidden_size)
    out, h, c = torch.lstm(x, (h0, h0), list(weights), lstm.bias, lstm.num_layers, lstm.dropout,
                           enc.training, lstm.bidirectional, lstm.batch_first)
    return out, h[-1], c[-1]


def _main_encode(model, features, pose0):
    """``ForceModel.encode`` of commit 48a17b0 with its standardisation: features standardised in one
    float32 pass, the towers' convs stacked into one mkldnn conv, ``torch.lstm`` on [frame, pose] at
    every frame."""
    if model.cfg.feature_norm:
        inv = 1 / model.feature_std
        features = torch.addcmul(-model.feature_mean * inv, features.float(), inv)
    encs = [t["encoder"] for t in (model.cp_tower, model.force_tower)]
    b, t = features.shape[:2]
    x = features.flatten(0, 1).float()
    w = torch.cat([e.frame.conv.weight for e in encs])
    bias = torch.cat([e.frame.conv.bias for e in encs])
    y = F.conv2d(x, w, bias).split([e.frame.conv.out_channels for e in encs], 1)
    frames = [e.frame.drop(F.leaky_relu(yi, 0.01)).reshape(b, t, -1) for e, yi in zip(encs, y)]
    xs = []
    for e, f in zip(encs, frames):
        e0 = e.init(pose0.float())[:, None].expand(-1, f.shape[1], -1)
        xs.append((torch.cat([f, e0], -1), *[w for layer in e.lstm.all_weights for w in layer]))
    return [_main_recur(e, *x) for e, x in zip(encs, xs)]


def main_forward(model: ForceModel, batch, features, sim) -> Prediction:
    """``ForceModel.forward`` of commit 48a17b0 (main before this speed work): the current forward with
    :func:`_main_encode` in place of ``encode`` (nothing else changed). Feed it float32 features, as that
    commit's ``batch_features`` returned."""
    model.encode = lambda f, p, *no_context: _main_encode(model, f, p)  # an instance attribute shadows the method
    try:
        return model(batch, features, sim)
    finally:
        del model.encode


@pytest.fixture()
def two_threads():
    """≥ 2 intra-op threads, the conditions these tests were written under (the towers then ran side by
    side, learn.concurrent, since removed)."""
    n = torch.get_num_threads()
    torch.set_num_threads(max(2, n))
    yield
    torch.set_num_threads(n)


def _setup(preset_name, mode, train_ds, **model_kw):
    cfg = preset(preset_name, mode)
    cfg = cfg.replace(model=dataclasses.replace(cfg.model, **model_kw))
    torch.manual_seed(0)
    model = ForceModel(cfg.model, 512, 49)
    means = train_mean_contacts(train_ds)
    model.set_contact_prior(torch.tensor(np.stack([means[n] for n in train_ds.objects.names])))
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    return cfg, model, sim


def _loss_and_grads(cfg, model, pred, batch, train_ds):
    model.zero_grad(set_to_none=True)
    loss = compute_loss(pred, batch, train_ds.objects, train_ds.reader.config.camera, cfg.mode, cfg.loss).total
    loss.backward()
    return loss.detach(), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


def _close(a, b, rtol):
    a, b = a.detach(), b.detach()
    scale = b.abs().max().clamp_min(1e-30)
    return float((a - b).abs().max() / scale) <= rtol


@pytest.mark.parametrize("mode,widths", [("joint", {}), ("joint", {"state_embed": 96}), ("separate", {})])
def test_fast_forward_and_gradients_equal_the_reference(mode, widths, two_threads, train_ds, train_table, mixed_batch):
    """state_embed 96 > mlp_hidden 64 folds the decoder's state MLP into its cell, as at the paper's widths."""
    cfg, model, sim = _setup("tiny", mode, train_ds, **widths)
    model.train()  # tiny has no dropout: train mode, deterministic, separate's teacher forcing on
    feats = train_table[mixed_batch.frame_index].float()
    new = model(mixed_batch, feats, sim)
    ln, gn = _loss_and_grads(cfg, model, new, mixed_batch, train_ds)
    ref = reference_forward(model, mixed_batch, feats, sim)
    lr, gr = _loss_and_grads(cfg, model, ref, mixed_batch, train_ds)
    for k in ("contacts", "contacts_used", "forces", "states"):
        assert _close(getattr(new, k), getattr(ref, k), 1e-5), k
    assert torch.equal(new.ok, ref.ok)
    assert _close(ln, lr, 1e-5)
    assert gn.keys() == gr.keys() and len(gn) == len(list(model.parameters()))
    bad = [n for n in gn if not _close(gn[n], gr[n], 1e-4)]
    assert not bad, bad


def test_paper_widths_give_the_reference_outputs(two_threads, train_ds, train_table, mixed_batch):
    cfg, model, sim = _setup("paper", "joint", train_ds)
    model.eval()  # dropout 0.3 off: the same network for both
    b = mixed_batch.select([0, 2])
    feats = train_table[b.frame_index].float()
    with torch.no_grad():
        new, ref = model(b, feats, sim), reference_forward(model, b, feats, sim)
    for k in ("contacts", "forces", "states"):
        assert _close(getattr(new, k), getattr(ref, k), 1e-5), k


def test_fd_workers_give_the_in_process_central_gradient(train_ds, mixed_batch):
    """``--fd-workers N``: the central FD-PyBullet step with its rollouts in worker processes. Two workers
    on the 2 + 2 rows of two objects get whole object groups: value and gradients equal the in-process ones
    bit for bit. Three split a group (the backend then runs 87 frames of an object through its read-back
    loop instead of its vectorised path): equal to ~1e-14 relative."""
    from learn.config import SimLayerConfig

    g = torch.Generator().manual_seed(0)
    order = [0, 2, 1, 3]  # objects interleaved: the workers sort rows by object and scatter them back
    b = mixed_batch.select(order)
    forces = 0.05 * torch.randn(len(b), 5, 3, generator=g, dtype=torch.float64)
    weights = torch.randn(len(b), 13, generator=g, dtype=torch.float64)
    got = []
    for workers in (0, 2, 3):
        sim = SimLayer(SimLayerConfig(grad="central", fd_workers=workers), train_ds.objects,
                       train_ds.reader.config.sim)
        ins = [b.state0.clone().requires_grad_(), forces.clone().requires_grad_(), b.contacts.clone().requires_grad_()]
        nxt, ok = sim.step(b.object_index, *ins)
        (nxt * weights).sum().backward()
        got.append([nxt.detach(), ok] + [x.grad for x in ins])
        assert (sim.fd_workers is not None) == (workers > 0)
    assert got[0][1].all() and all(bool(x.abs().sum() > 0) for x in got[0][2:])
    assert all(torch.equal(a, b) for a, b in zip(got[0], got[1]))
    assert all(_close(a.double(), b.double(), 1e-12) for a, b in zip(got[0], got[2]))
    with pytest.raises(ForceoptError, match="fd-workers: only --grad central"):
        SimLayerConfig(grad="exact", fd_workers=2)


def test_paper_widths_give_main_s_loss_and_gradients(two_threads, train_ds, train_table, mixed_batch):
    """The pose-once LSTM layer, the folded standardisation and the GEMM frame embedding at the paper's
    widths: the loss and every parameter's gradient of main's forward (commit 48a17b0), in training
    (dropout off so that both draw nothing), to float rounding."""
    cfg, model, sim = _setup("paper", "joint", train_ds, dropout=0.0)
    model.set_feature_stats(train_table)  # a non-trivial standardisation to fold
    model.train()
    cached = train_table[mixed_batch.frame_index]
    assert cached.dtype == torch.float16
    new = model(mixed_batch, cached, sim)
    ln, gn = _loss_and_grads(cfg, model, new, mixed_batch, train_ds)
    old = main_forward(model, mixed_batch, cached.float(), sim)
    lo, go = _loss_and_grads(cfg, model, old, mixed_batch, train_ds)
    for k in ("contacts", "forces", "states"):
        assert _close(getattr(new, k), getattr(old, k), 1e-5), k
    assert _close(ln, lo, 1e-5)
    assert gn.keys() == go.keys() and len(gn) == len(list(model.parameters()))
    bad = [n for n in gn if not _close(gn[n], go[n], 1e-4)]
    assert not bad, bad


@pytest.mark.parametrize("p_width", [3, 0])
def test_lstm_layer_is_torch_lstm_on_the_concatenated_input(p_width):
    from learn.lstm import lstm_layer

    torch.manual_seed(0)
    b, t, f, h = 4, 5, 7, 6
    x = torch.randn(b, t, f, requires_grad=True)
    s = torch.randn(b, p_width, requires_grad=True)
    lstm = torch.nn.LSTM(f + p_width, h)
    ws = list(lstm.all_weights[0])
    g_out, g_c = torch.randn(t, b, h), torch.randn(b, h)
    got = []
    for mine in (True, False):
        if mine:
            out, c = lstm_layer(x, s, *ws)
        else:
            out, (_, c) = lstm(torch.cat([x, s[:, None].expand(-1, t, -1)], -1).transpose(0, 1))
            c = c[0]
        ((out * g_out).sum() + (c * g_c).sum()).backward()
        got.append([out.detach(), c.detach()] + [v.grad.clone() for v in [x, s] + ws])
        for v in [x, s] + ws:
            v.grad = None
    for a, r in zip(*got):
        assert torch.allclose(a, r, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("training, p", [(True, 1.0), (False, 0.5)])
def test_encoder_recurrence_keeps_nn_lstm_dropout_between_layers(training, p):
    """The encoder runs its first LSTM layer outside torch.lstm; nn.LSTM's dropout on that layer's output
    must still apply. p = 1 in training is deterministic (the second layer sees zeros, as in nn.LSTM);
    in evaluation dropout is off whatever p."""
    from learn.parts import SequenceEncoder

    torch.manual_seed(0)
    enc = SequenceEncoder(c_in=4, spatial=1, embed=6, init_embed=3, hidden=5, layers=2, mlp_hidden=4, dropout=0.0)
    enc.lstm.dropout = p
    enc.train(training)
    x, e0 = torch.randn(2, 4, 6), torch.randn(2, 3)
    weights = [w for layer in enc.lstm.all_weights for w in layer]
    out, h, c = enc.recur(x, e0, *weights)
    ref, (h_n, c_n) = enc.lstm(torch.cat([x, e0[:, None].expand(-1, 4, -1)], -1))
    assert torch.allclose(out, ref, atol=1e-6) and torch.allclose(h, h_n[-1], atol=1e-6)
    assert torch.allclose(c, c_n[-1], atol=1e-6)


@pytest.mark.parametrize("dtype", [torch.float16, torch.float32])
def test_pointwise_conv_is_a_1x1_conv(dtype):
    """Chunked (N > CHUNK frames), float16 input as the cache gives it and float32 with an input gradient
    (fine-tuning), a bias that varies over the map."""
    from learn.pointwise import CHUNK, pointwise_conv

    torch.manual_seed(0)
    n, c, e = CHUNK + 9, 16, 5
    x = torch.randn(n, c, 3, 3).to(dtype).requires_grad_(dtype == torch.float32)
    w = torch.randn(e, c, requires_grad=True)
    bias = torch.randn(e, 9, requires_grad=True)
    g = torch.randn(n, e, 3, 3)
    got = []
    for mine in (True, False):
        if mine:
            y = pointwise_conv(x.flatten(2), w, bias).view(n, e, 3, 3)
        else:
            y = F.conv2d(x.float(), w[:, :, None, None]) + bias.view(e, 3, 3)
        (y * g).sum().backward()
        dx = [x.grad.clone()] if x.requires_grad else []
        got.append([y.detach(), w.grad.clone(), bias.grad.clone()] + dx)
        for v in (x, w, bias):
            v.grad = None
    for a, r in zip(*got):
        assert a.dtype == r.dtype and _close(a, r, 1e-5)  # relative to the largest entry: ~2,400-term sums
