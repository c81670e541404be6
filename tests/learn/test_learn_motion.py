"""The motion channels: the features' differences over time."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from learn import baselines as bl
from learn.config import ModelConfig, preset
from learn.model import ForceModel
from learn.parts import MOTION_CLIP, motion_channels, motion_scale, savgol_operators
from learn.simulate import SimLayer


def test_the_second_difference_is_the_acceleration_of_the_frame_before():
    t = torch.arange(6, dtype=torch.float64)
    x = (0.5 * 0.3 * t ** 2 + 0.1 * t)[None, :, None, None, None]  # (1, 6, 1, 1, 1): a = 0.3 per frame²
    out = motion_channels(x, torch.ones(2, 1, 1))
    assert out.shape == (1, 6, 3, 1, 1) and torch.equal(out[:, :, 0], x.float()[:, :, 0])
    d1, d2 = out[0, :, 1, 0, 0], out[0, :, 2, 0, 0]
    assert d1[0] == 0 and d2[0] == 0 and d2[1] == 0  # no predecessor: no difference
    # tanh's soft clip shrinks d by at most d²/(3·CLIP²) relative
    tol = 1.01 * float(d1.abs().max()) ** 2 / (3 * MOTION_CLIP ** 2) + 1e-6  # + float32 rounding
    assert torch.allclose(d1[1:], (x[0, 1:] - x[0, :-1]).flatten().float(), rtol=tol)
    assert torch.allclose(d2[2:], torch.full((4,), 0.3), rtol=tol)
    only = motion_channels(x, torch.ones(2, 1, 1), keep=False)
    assert torch.equal(only, out[:, :, 1:])
    jump = motion_channels(torch.tensor([0.0, 0.0, 1e6])[None, :, None, None, None], torch.ones(2, 1, 1))
    assert float(jump[:, :, 1:].abs().max()) <= MOTION_CLIP  # a dropped keypoint's jump is clipped


def test_the_motion_scale_is_robust_to_a_jump_between_recordings():
    ramp = torch.cat([torch.arange(50.0) * 0.01, 100 + torch.arange(50.0) * 0.03])  # two recordings
    table = torch.stack([ramp, torch.zeros(100)], 1)[..., None, None]  # (100, 2, 1, 1)
    s = motion_scale(table, torch.full((2, 1, 1), 1e-3))
    # channel 0's steps are 0.01 and 0.03 (and one jump of 100): its MAD is half their spread
    assert s.shape == (4, 1, 1) and 0.005 < float(s[0]) < 0.04
    assert float(s[1]) == pytest.approx(1e-3)  # a constant channel: the floor


@pytest.mark.parametrize("frames,window", [(10, 5), (10, 7), (6, 7), (4, 7), (3, 3)])
def test_the_smoothed_derivatives_are_exact_on_a_constant_acceleration(frames, window):
    # a quadratic in time (per frame): velocity b + 2ct at every frame, acceleration 2c, ends included
    t = torch.arange(frames, dtype=torch.float64)
    b, c = 0.7, -0.15
    x = 3.0 + b * t + c * t ** 2
    D1, D2 = savgol_operators(frames, window)
    assert D1.shape == D2.shape == (frames, frames)
    scale = float(x.abs().max())
    torch.testing.assert_close(D1 @ x, b + 2 * c * t, rtol=0, atol=1e-12 * scale * frames)
    torch.testing.assert_close(D2 @ x, torch.full((frames,), 2 * c, dtype=torch.float64), rtol=0,
                               atol=1e-12 * scale * frames)
    # each row reads one window of frames: the smoothing never crosses more than `window` frames
    assert int((D2 != 0).sum(1).max()) <= window


def test_the_smoothed_motion_scale_is_the_filters_noise_gain():
    from scipy.signal import savgol_coeffs

    g = torch.Generator().manual_seed(0)
    table = torch.randn(40000, 1, 1, 1, generator=g, dtype=torch.float64)  # white noise, sd 1
    s = motion_scale(table, torch.full((1, 1, 1), 1e-6), window=7)
    for k in (1, 2):  # a linear filter scales white noise by its coefficients' 2-norm
        gain = float(torch.linalg.vector_norm(torch.from_numpy(savgol_coeffs(7, 2, deriv=k))))
        assert float(s[k - 1]) == pytest.approx(gain, rel=0.03)
    raw = motion_scale(table, torch.full((1, 1, 1), 1e-6))
    assert float(s[1]) < 0.25 * float(raw[1])  # the acceleration's jitter is what the window averages out


def test_the_motion_window_is_checked():
    for bad in (1, 2, 4, -3):
        with pytest.raises(Exception, match="motion_window"):
            ModelConfig(motion="only", motion_window=bad)
    with pytest.raises(Exception, match="motion_window"):
        ModelConfig(motion="none", motion_window=5)


@pytest.mark.parametrize("motion,window", [("add", 0), ("only", 0), ("only", 5)])
def test_with_motion_channels_the_model_still_starts_at_the_static_hold(motion, window, train_ds, train_table,
                                                                       mixed_batch):
    cfg = preset("tiny", "gt-cp")
    mcfg = dataclasses.replace(cfg.model, motion=motion, motion_window=window)
    torch.manual_seed(0)
    model = ForceModel(mcfg, 512, 49)
    model.set_feature_stats(train_table[:200])
    assert model.force_tower["encoder"].frame.conv.in_channels == (3 if motion == "add" else 2) * 512
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    pred = model(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
    forces, states, ok = bl.static_hold(mixed_batch, train_ds.objects, sim)
    assert torch.equal(pred.forces.detach(), forces) and torch.equal(pred.states.detach(), states)
    with pytest.raises(Exception, match="motion"):
        ModelConfig(motion="both")


def test_the_motion_scales_are_measured_without_feature_standardisation_too():
    from learn import train as T

    cfg = preset("tiny", "gt-cp")
    cfg = cfg.replace(model=dataclasses.replace(cfg.model, motion="only", feature_norm=False))
    ctx = T.build(cfg, None, progress=False)
    assert not torch.equal(ctx.model.motion_scale, torch.ones_like(ctx.model.motion_scale))
