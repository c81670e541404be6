"""PnP pose tracks: exact on noise-free keypoints, reasonable with noise, unsolvable frames, errors."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.annotate.poses import keypoints_px_to_poses
from forceopt.errors import ForceoptError
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from tests.annotate.synthetic import box_object, clip_poses, project_object_points
from tests.common import assert_close, rng


def _keypoints(seed: int, n_frames: int = 12, noise_px: float = 0.0, drop: float = 0.0):
    g = rng(seed)
    obj = box_object()
    poses = clip_poses(n_frames, g)
    kp = project_object_points(poses, obj.keypoints) + noise_px * g.normal(size=(n_frames, 10, 2))
    visible = g.random((n_frames, 10)) >= drop
    kp[~visible] = np.nan
    return obj, poses, kp, visible


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_keypoints_give_the_true_poses(seed):
    obj, poses, kp, vis = _keypoints(seed, drop=0.2)
    vis[:, :4] = True  # at least 4 points per frame
    kp[:, :4] = project_object_points(poses, obj.keypoints[:4])
    track = keypoints_px_to_poses(kp, vis, obj.keypoints, DATASETFORCE_CAMERA).with_ground_truth(poses)
    assert track.solved.all()
    assert track.rotation_error.max() <= 1e-6
    assert track.translation_error_m.max() <= 1e-6
    assert track.rms_px.max() <= 1e-6
    assert_close(np.abs((track.poses[:, 3:] * poses[:, 3:]).sum(1)), np.ones(len(poses)), atol=1e-9)


def test_two_px_noise_is_reasonable():
    obj, poses, kp, vis = _keypoints(5, n_frames=20, noise_px=2.0)
    track = keypoints_px_to_poses(kp, vis, obj.keypoints, DATASETFORCE_CAMERA).with_ground_truth(poses)
    assert track.solved.all()
    # 2 px on a ~0.2 m box at 0.6 m (≈ 350 px across): ~1e-2 rad, a few mm in depth
    assert np.median(track.rotation_error) <= 1e-4 and track.rotation_error.max() <= 1e-3
    assert np.median(track.translation_error_m) <= 5e-3
    assert (track.rms_px > 0.5).all() and (track.rms_px < 4.0).all()
    # a pose fitted to noisy points fits them better than the true pose does
    true_rms = np.sqrt(np.mean(((project_object_points(poses, obj.keypoints) - kp) ** 2).sum(-1), axis=1))
    assert (track.rms_px <= true_rms + 1e-9).all()


def test_frames_with_too_few_keypoints_stay_unsolved():
    obj, poses, kp, vis = _keypoints(3, n_frames=6)
    vis[2, 3:] = False      # 3 visible
    kp[2, 3:] = np.nan
    vis[4] = False          # none visible
    kp[4] = np.nan
    track = keypoints_px_to_poses(kp, vis, obj.keypoints, DATASETFORCE_CAMERA).with_ground_truth(poses)
    assert track.solved.tolist() == [True, True, False, True, False, True]
    assert np.isnan(track.poses[[2, 4]]).all() and np.isnan(track.rotation_error[[2, 4]]).all()
    assert track.n_visible.tolist()[2] == 3 and track.n_visible[4] == 0
    assert track.rotation_error[track.solved].max() <= 1e-6
    s = track.summary()
    assert s["solved_fraction"] == pytest.approx(4 / 6) and s["median_rotation_error"] <= 1e-6


def test_bad_input():
    obj, _, kp, vis = _keypoints(0, n_frames=3)
    cam = DATASETFORCE_CAMERA
    with pytest.raises(ForceoptError, match=r"keypoints_px: expected shape \(3, 10, 2\)"):
        keypoints_px_to_poses(kp[:, :9], vis, obj.keypoints, cam)
    with pytest.raises(ForceoptError, match="no keypoint is visible"):
        keypoints_px_to_poses(kp, np.zeros_like(vis), obj.keypoints, cam)
    with pytest.raises(ForceoptError, match="visible: must be a bool array"):
        keypoints_px_to_poses(kp, vis.astype(int), obj.keypoints, cam)
    with pytest.raises(ForceoptError, match="min_visible"):
        keypoints_px_to_poses(kp, vis, obj.keypoints, cam, min_visible=3)

