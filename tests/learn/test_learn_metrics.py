"""learn.metrics: the KP error as the authors compute it (predictions clamped to ±5000 px)."""

import numpy as np

from learn.metrics import KP_CLAMP_PX, clip_metrics


def _clip(sim_px):
    t, n = sim_px.shape[:2]
    annotated = np.full((t, n, 2), 100.0)
    visible = np.ones((t, n), bool)
    visible[1, 0] = False
    annotated[1, 0] = np.nan  # invisible entries may hold NaN; they must not reach the mean
    states = np.zeros((t, 13))
    states[:, 6] = 1.0
    return clip_metrics("c", "o", sim_px=sim_px, annotated_px=annotated, visible=visible, states=states,
                        poses=states[:, :7])


def test_kp_error_is_the_mean_distance_over_visible_keypoints_of_the_simulated_frames():
    sim = np.full((3, 10, 2), 100.0)
    sim[0] += 50.0  # frame 0 is the given initial state: not scored
    sim[2, :, 0] += 3.0  # 3 px off in frame 2, exact in frame 1
    m = _clip(sim)
    assert np.isclose(m.kp_px, 3.0 * 10 / 19)  # 19 visible keypoints in frames 1..2


def test_a_diverging_prediction_is_clamped_like_the_authors_metric():
    sim = np.full((3, 10, 2), 100.0)
    sim[2, 4] = (1e16, -1e16)  # a blown-up keypoint
    m = _clip(sim)
    far = np.hypot(KP_CLAMP_PX - 100.0, -KP_CLAMP_PX - 100.0)
    assert np.isclose(m.kp_px, far / 19)
