"""Annotation outliers judged along each keypoint's image track (frames too sparse for a pose), and the
fit's rescue that uses them on a fit that does not explain its annotations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forceopt.errors import ForceoptError
from forceopt.fit import FitConfig, fit_sequence
from forceopt.fit.pipeline import _fit_sequence, _single_threaded_blas
from forceopt.fit.scales import TRACK_MIN_PX, track_outliers
from tests.fit.synthetic import make_sequence


def _tracks(n_frames: int = 12, n_points: int = 6, noise_px: float = 0.0, seed: int = 0):
    """(T, N, 2) smooth image tracks with Gaussian noise: cubic in time, ~20 px per frame and ≤ ~1 px per
    frame² (the benchmark's clean tracks interpolate to < 3 px)."""
    g = np.random.default_rng(seed)
    t = np.arange(n_frames, dtype=float)[:, None, None]
    c = g.normal(0.0, 1.0, (4, n_points, 2)) * np.array([400.0, 20.0, 0.5, 0.01])[:, None, None]
    x = c[0] + c[1] * t + c[2] * t ** 2 + c[3] * t ** 3
    return x + g.normal(0.0, noise_px, x.shape) if noise_px else x


@pytest.mark.parametrize("noise_px", [0.0, 3.0])
def test_clean_tracks_give_no_outlier(noise_px):
    x = _tracks(noise_px=noise_px)
    vis = np.random.default_rng(1).random(x.shape[:2]) > 0.2  # 20 % drops: gaps in the tracks
    assert not track_outliers(x, vis, max(noise_px, 1e-3)).any()


@pytest.mark.parametrize("noise_px", [0.0, 3.0])
def test_clicks_far_off_their_track_are_found_inside_and_at_the_ends(noise_px):
    x = _tracks(noise_px=noise_px)
    vis = np.ones(x.shape[:2], bool)
    vis[4, 2] = vis[7, 2] = False  # a gap beside an outlier: the uneven stencil must not blame [6, 2]
    bad = [(5, 2), (6, 0), (0, 3), (11, 4), (3, 5)]
    for t, k in bad:
        x[t, k] += 60.0 * np.array([0.6, -0.8])  # the benchmark's outliers: 40–80 px
    out = track_outliers(x, vis, max(noise_px, 1e-3))
    assert sorted(map(tuple, np.argwhere(out).tolist())) == sorted(bad)


def test_a_click_just_inside_the_threshold_stays():
    """Below both max(4·√2·σ, TRACK_MIN_PX) and its noise gain, a shifted click is not an outlier."""
    x = _tracks()
    vis = np.ones(x.shape[:2], bool)
    x[6, 1, 0] += 0.9 * TRACK_MIN_PX
    assert not track_outliers(x, vis, 1e-3).any()
    x[6, 1, 0] += 2.0 * TRACK_MIN_PX
    assert track_outliers(x, vis, 1e-3)[6, 1]


def _sparse_with_far_clicks(seq, frames=(2, 5, 7), n_keep: int = 3, shift=(48.0, -36.0), seed: int = 2):
    """Every frame after the first keeps ``n_keep`` visible points (drawn by ``seed``); in ``frames`` one
    of them, each on another keypoint, is clicked ``shift`` px off. Returns the sequence and the (T, N)
    mask of those clicks."""
    g = np.random.default_rng(seed)
    vis = seq.visible.copy()
    for t in range(1, seq.n_frames):
        idx = np.flatnonzero(vis[t])
        vis[t, g.choice(idx, size=max(0, idx.size - n_keep), replace=False)] = False
    kp = np.where(vis[..., None], seq.keypoints_px, np.nan)
    bad = np.zeros(vis.shape, bool)
    for t in frames:
        k = next(k for k in np.flatnonzero(vis[t]) if not bad[:, k].any())  # one per track: two bad
        # clicks among a track's 4 points cannot be told from two good ones
        kp[t, k] += shift
        bad[t, k] = True
    return dataclasses.replace(seq, visible=vis, keypoints_px=kp), bad


def test_a_fit_that_does_not_explain_its_clicks_is_refitted_without_those_their_tracks_reject():
    """Three far clicks in 3-point frames: no pose can judge them. With the refinement off (so the
    trajectory cannot set them aside either) the first fit leaves a residual far above σ̂; the result
    is the refit without exactly those clicks, with a lower residual and net-force error."""
    seq, bad = _sparse_with_far_clicks(make_sequence(2))
    cfg = FitConfig(refine=False)
    first = _fit_sequence(seq, cfg, None, seq.force_frame)
    assert first.noise.n_outliers == 0 and first.residual_rms_px > 3.0 * max(first.noise.sigma_px, 1.0)
    r = fit_sequence(seq, cfg)
    assert np.array_equal(r.noise.outliers, bad)
    assert "keypoint tracks reject" in r.message
    assert r.residual_rms_px < 0.1 * first.residual_rms_px  # measured 0.04 vs 13.3 px
    assert r.ground_truth.net_force_rel_error < 0.2 * first.ground_truth.net_force_rel_error  # 1.5 vs 52 %


def test_the_rescue_can_be_switched_off():
    seq, _ = _sparse_with_far_clicks(make_sequence(2))
    r = fit_sequence(seq, FitConfig(refine=False, rescue=False))
    assert r.noise.n_outliers == 0 and "keypoint tracks reject" not in r.message


def test_a_fit_that_explains_its_clicks_is_not_refitted():
    seq, _ = _sparse_with_far_clicks(make_sequence(2), frames=())
    r = fit_sequence(seq, FitConfig(refine=False))
    with _single_threaded_blas():  # as fit_sequence runs it: the same code on the same thread count
        first = _fit_sequence(seq, FitConfig(refine=False), None, seq.force_frame)
    assert "keypoint tracks reject" not in r.message
    # the first fit itself, bit for bit (not a refit that happens to land close)
    assert r.residual_rms_px == first.residual_rms_px
    np.testing.assert_array_equal(r.forces, first.forces)


def test_a_rescue_that_would_leave_nothing_to_fit_keeps_the_first_fit(monkeypatch):
    """The refit also sets aside the per-frame outliers of the noise estimate; when those and the clicks
    the tracks reject together cover every annotation after frame 0, there is nothing to refit and the
    first fit stands (it used to end the fit in "no keypoint is visible after the first frame")."""
    from forceopt.fit import pipeline
    from forceopt.fit.stages import rescue, start

    seq, _ = _sparse_with_far_clicks(make_sequence(2))
    spare = tuple(np.argwhere(seq.visible[1:])[0] + [1, 0])  # the one click the tracks do not reject
    estimate = start.estimate_noise_px

    def estimate_with_spare(*args, **kwargs):  # ... which the per-frame test sets aside instead
        noise = estimate(*args, **kwargs)
        out = np.zeros(seq.visible.shape, bool) if noise.outliers is None else noise.outliers.copy()
        out[spare] = True
        return dataclasses.replace(noise, outliers=out)

    def reject_all_but_spare(keypoints_px, visible, sigma_px):
        out = visible.copy()
        out[0], out[spare] = False, False
        return out

    calls, fit = [], pipeline._fit_sequence

    def recorded(*args, **kwargs):  # each fit's outcome: its result, or the error it raised
        try:
            calls.append(fit(*args, **kwargs))
        except ForceoptError as e:
            calls.append(e)
            raise
        return calls[-1]

    monkeypatch.setattr(start, "estimate_noise_px", estimate_with_spare)
    monkeypatch.setattr(rescue, "track_outliers", reject_all_but_spare)
    monkeypatch.setattr(pipeline, "_fit_sequence", recorded)
    r = fit_sequence(seq, FitConfig(refine=False))
    assert len(calls) == 2 and isinstance(calls[1], ForceoptError)  # the rescue was tried, found nothing
    assert r is calls[0] and r.residual_rms_px > 3.0 * max(r.noise.sigma_px, 1.0)
