"""The hand-written layers (learn.lstm, learn.pointwise) run on the CPU, where their gain was measured;
on any other device the encoder uses torch's own LSTM and convolution. The ``meta`` device stands in
for a GPU: it has shapes and no values."""

from __future__ import annotations

import pytest
import torch

import learn.parts as P


def _encoder():
    torch.manual_seed(0)
    return P.SequenceEncoder(c_in=8, spatial=4, embed=3, init_embed=5, hidden=6, layers=2, mlp_hidden=7,
                             dropout=0.0)


@pytest.fixture()
def calls(monkeypatch):
    seen = []
    lstm, conv = P.lstm_layer, P.pointwise_conv
    monkeypatch.setattr(P, "lstm_layer", lambda *a: seen.append("lstm") or lstm(*a))
    monkeypatch.setattr(P, "pointwise_conv", lambda *a: seen.append("pointwise") or conv(*a))
    return seen


@pytest.mark.parametrize("device", ["cpu", "meta"])
def test_the_layers_follow_the_device(device, calls):
    enc = _encoder().to(device)
    feats, pose0 = torch.randn(2, 3, 8, 2, 2, device=device), torch.randn(2, 7, device=device)
    out, (h, c) = enc(feats, pose0)
    assert out.shape == (2, 3, 6) and h.shape == c.shape == (2, 6) and out.device.type == device
    assert calls == (["pointwise", "lstm"] if device == "cpu" else [])


def test_torch_lstm_path_gives_the_hand_written_numbers():
    enc = _encoder().double()
    x, e0 = torch.randn(2, 3, 12, dtype=torch.float64), torch.randn(2, 5, dtype=torch.float64)
    weights = [t for layer in enc.lstm.all_weights for t in layer]
    ours = enc.recur(x, e0, *weights)
    theirs = P._torch_lstm(enc.lstm, x, e0, weights, enc.training)
    for a, b in zip(ours, theirs):
        assert torch.allclose(a, b, rtol=1e-12, atol=1e-12)
