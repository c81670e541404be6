"""The sequence's own scales: σ̂ from per-frame pose fits, outliers set aside, weights in px²/N²."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.fit.scales import (SIGMA_ASSUMED_PX, SIGMA_FLOOR_PX, SIGMA_PRIOR_MIN_PX, NoiseEstimate, ProblemScales,
                                 estimate_noise_px)
from forceopt.fit.verdict import judge
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.geometry.projection import state_to_keypoints_px


def _scene(seed: int, n_frames: int = 40):
    gen = np.random.default_rng(seed)
    pts = gen.uniform(-0.06, 0.06, (10, 3))
    states = np.zeros((n_frames, 13))
    states[:, :3] = [0.02, -0.01, 0.7]
    states[:, 3:7] = Rotation.random(n_frames, random_state=seed).as_quat()
    clean = np.asarray(state_to_keypoints_px(states, pts, DATASETFORCE_CAMERA), float)
    return gen, pts, states, clean


def _estimate(obs, vis, states, pts):
    solved = np.ones(len(states), bool)
    return estimate_noise_px(obs, vis, states[:, :7], solved, pts, DATASETFORCE_CAMERA)


def test_sigma_is_recovered_and_outliers_set_aside():
    gen, pts, states, clean = _scene(0)
    vis = np.ones(clean.shape[:2], bool)
    obs = clean + gen.normal(0, 3.0, clean.shape)
    obs[5, 2] += [60.0, -40.0]  # two far clicks
    obs[17, 7] += [-50.0, 0.0]
    # poses as the initialisation would give them: each frame's own (here: the true pose, close enough)
    est = _estimate(obs, vis, states, pts)
    assert 2.6 < est.sigma_px < 3.4 and not est.at_floor
    assert est.outliers[5, 2] and est.outliers[17, 7] and est.n_outliers <= 4


def test_noise_free_annotations_sit_at_the_floor():
    _, pts, states, clean = _scene(1)
    vis = np.ones(clean.shape[:2], bool)
    est = _estimate(clean, vis, states, pts)
    assert est.at_floor and est.sigma_px == SIGMA_FLOOR_PX and est.n_outliers == 0


def test_a_clip_without_redundancy_is_assumed_noisy_not_taken_for_noise_free():
    """≤ 2 points per frame, never one point in 4 consecutive frames: nothing tells noise from motion.
    Clean or 5 px noisy, σ̂ is the assumed value (not the floor, which would make the prior 100× too
    weak on noisy clicks), and the verdict says so."""
    gen, pts, states, clean = _scene(2, n_frames=12)
    vis = np.zeros(clean.shape[:2], bool)
    for t in range(len(states)):
        vis[t, [(t // 3) % 10, (t // 3 + 5) % 10]] = True  # two points, each for 3 frames at a time
    for obs in (clean, clean + gen.normal(0, 5.0, clean.shape)):
        est = _estimate(np.where(vis[..., None], obs, np.nan), vis, states, pts)
        assert not est.estimated and not est.at_floor and est.sigma_px == SIGMA_ASSUMED_PX
    # ... while one track over 4 frames (a keypoint followed in time) is enough to measure it
    vis[:, 0] = True
    obs = clean + gen.normal(0, 5.0, clean.shape)
    est = _estimate(np.where(vis[..., None], obs, np.nan), vis, states, pts)
    assert est.estimated
    forces = np.zeros((len(states) - 1, 5, 3))
    v = judge(solver_failed=False, message="", finite=True, kp_error_px=1.0, kp_error_init_px=5.0,
              residual_rms_px=3.0, sigma_px=SIGMA_ASSUMED_PX, sigma_at_floor=False, visible=np.ones_like(vis),
              forces=forces, weight_N=1.0, cone_violation_N=0.0, sigma_estimated=False)
    assert any("not measurable" in n for n in v.notes)  # a note: such fits are not less accurate


def test_weights_follow_noise_and_weight():
    light = ProblemScales(NoiseEstimate(3.0, False, 100), force_N=0.6)
    heavy = ProblemScales(NoiseEstimate(3.0, False, 100), force_N=6.0)
    assert np.isclose(light.weight_px2_per_N2(100.0) / heavy.weight_px2_per_N2(100.0), 100.0)
    clean = ProblemScales(NoiseEstimate(SIGMA_FLOOR_PX, True, 100), force_N=6.0)
    assert np.isclose(clean.weight_px2_per_N2(1.0), SIGMA_PRIOR_MIN_PX ** 2 / 36.0)
