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
    from learn import training as T

    cfg = preset("tiny", "gt-cp")
    cfg = cfg.replace(model=dataclasses.replace(cfg.model, motion="only", feature_norm=False))
    ctx = T.build(cfg, None, progress=False)
    assert not torch.equal(ctx.model.motion_scale, torch.ones_like(ctx.model.motion_scale))


@pytest.mark.parametrize("before,after", [(0, 0), (3, 3), (1, 2), (3, 0)])
def test_context_windows_are_exact_and_read_only_frames_that_exist(before, after):
    frames, window, pad = 10, 7, 3
    D1, D2 = savgol_operators(frames, window, pad, before, after)
    assert D1.shape == D2.shape == (frames, frames + 2 * pad)
    missing = list(range(pad - before)) + list(range(pad + frames + after, frames + 2 * pad))
    assert not D1[:, missing].any() and not D2[:, missing].any()
    t = torch.arange(-pad, frames + pad, dtype=torch.float64)  # clip frame 0 at column `pad`
    b, c = 0.7, -0.15
    x = 3.0 + b * t + c * t ** 2
    atol = 1e-12 * float(x.abs().max()) * frames
    torch.testing.assert_close(D1 @ x, b + 2 * c * t[pad:pad + frames], rtol=0, atol=atol)
    torch.testing.assert_close(D2 @ x, torch.full((frames,), 2 * c, dtype=torch.float64), rtol=0, atol=atol)
    if before == after == 0:  # no context: the clip's own operators, padded with zero columns
        own = savgol_operators(frames, window)
        assert torch.equal(D1[:, pad:pad + frames], own[0]) and torch.equal(D2[:, pad:pad + frames], own[1])
    if before == pad:  # a centred window: frame 0's acceleration is read past the clip's start
        assert D2[1, :pad].any()


def test_motion_channels_read_the_context_each_clip_has():
    g = torch.Generator().manual_seed(0)
    frames, pad = 10, 3
    ctx = torch.randn(2, frames + 2 * pad, 4, 1, 1, generator=g, dtype=torch.float64)
    clip = ctx[:, pad:pad + frames]
    reach = torch.tensor([[0, 0], [3, 1]])
    out = motion_channels(clip, torch.ones(8, 1, 1), keep=False, window=7, context=ctx, reach=reach)
    alone = motion_channels(clip, torch.ones(8, 1, 1), keep=False, window=7)
    torch.testing.assert_close(out[0], alone[0])  # no context: as if the clip were alone
    D1, D2 = savgol_operators(frames, 7, pad, 3, 1)
    d = torch.cat([torch.einsum("st,tc->sc", D1, ctx[1, :, :, 0, 0]), torch.einsum("st,tc->sc", D2, ctx[1, :, :, 0, 0])], 1)
    expect = MOTION_CLIP * torch.tanh(d / MOTION_CLIP)
    torch.testing.assert_close(out[1, :, :, 0, 0], expect.float())
    assert not torch.allclose(out[1], alone[1])


def test_the_dataset_carries_each_clips_recording_context(train_ds):
    from learn.data import ClipDataset, collate

    cfg = dataclasses.replace(preset("tiny").data, motion_context=3, reverse=True)
    ds = ClipDataset(None, "train", cfg, load_frames=False)
    assert ds.frame_paths[:len(train_ds.frame_paths)] == train_ds.frame_paths  # the clips' rows first
    n = len(ds.sequences)
    for i in range(n):
        s, item = ds.sequences[i], ds[i]
        ext, reach = item["context_index"], item["context_reach"]
        assert torch.equal(ext[3:13], item["frame_index"])
        b, a = reach.tolist()
        assert b == min(3, s.meta["start_frame"])  # a recording's first frames have no past
        rec_frames = ds.reader.context_frames(s.id, 3)
        assert [ds.frame_paths[r] for r in ext[3 - b:3].tolist()] == [ds.reader.frame_path(f) for f in rec_frames[0]]
        assert [ds.frame_paths[r] for r in ext[13:13 + a].tolist()] == [ds.reader.frame_path(f) for f in rec_frames[1]]
        rev = ds[n + i]  # the time-reversed copy: the context reversed, before and after swapped
        assert torch.equal(rev["context_index"], ext.flip(0)) and rev["context_reach"].tolist() == [a, b]
    assert any(ds[i]["context_reach"].tolist() == [3, 3] for i in range(n))
    batch = collate([ds[0], ds[1]])
    assert batch.context_index.shape == (2, 16) and batch.context_reach.shape == (2, 2)


def test_context_stops_at_a_dropped_frame(tmp_path_factory):
    from learn.data import ClipDataset
    from tests.data.test_cli_timing import OBJECT, gap_dataset

    root, clip, frame, _ = gap_dataset.__wrapped__(tmp_path_factory)  # the interval ending at `frame` is 2/fps
    with pytest.warns(UserWarning, match="not evenly spaced"):  # the clips across the gap are left out
        ds = ClipDataset(root, "test", dataclasses.replace(preset("tiny").data, motion_context=3), load_frames=False)
    near = [s for s in ds.sequences if (s.object.name, s.meta["clip_ind"]) == (OBJECT, clip)]
    reach = []
    for s in near:
        before, after = ds.reader.context_frames(s.id, 3)
        start, end = s.meta["start_frame"], s.meta["start_frame"] + len(s.frames)
        assert not start - len(before) < frame <= start  # no interval of the context crosses the gap
        assert not end - 1 < frame < end + len(after)
        reach.append((start, len(before)))
    assert (frame, 0) in reach and (frame + 3, 3) in reach  # the clip just after the gap has no past


def test_motion_context_is_checked():
    from forceopt.errors import ForceoptError

    cfg = preset("tiny", "gt-cp")
    with pytest.raises(ForceoptError, match="motion_context"):
        cfg.replace(data=dataclasses.replace(cfg.data, motion_context=3))  # no smoothed motion channels
    with pytest.raises(ForceoptError, match="motion_context"):
        dataclasses.replace(cfg.data, motion_context=-1)
    ok = cfg.replace(data=dataclasses.replace(cfg.data, motion_context=3),
                     model=dataclasses.replace(cfg.model, motion="only", motion_window=7))
    assert ok.data.motion_context == 3


def test_with_context_the_model_still_starts_at_the_static_hold(train_table):
    from learn.data import ClipDataset, collate
    from learn.features import batch_features

    cfg = preset("tiny", "gt-cp")
    ds = ClipDataset(None, "train", dataclasses.replace(cfg.data, motion_context=3), load_frames=False)
    torch.manual_seed(0)
    model = ForceModel(dataclasses.replace(cfg.model, motion="only", motion_window=7), 512, 49)
    model.set_feature_stats(train_table[:200])
    sim = SimLayer(cfg.sim, ds.objects, ds.reader.config.sim)
    batch = collate([ds[i] for i in (0, 5, len(ds) - 1)])
    feats = batch_features(None, train_table, batch)
    assert feats.shape[1] == 16
    pred = model(batch, feats, sim)
    forces, states, _ = bl.static_hold(batch, ds.objects, sim)
    assert torch.equal(pred.forces.detach(), forces) and torch.equal(pred.states.detach(), states)
