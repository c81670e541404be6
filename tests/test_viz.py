"""forceopt.viz: overlays land where the camera model says, and marks are drawn in their colours."""

from __future__ import annotations

import numpy as np

from forceopt.geometry.camera import DATASETFORCE_CAMERA as CAM
from forceopt.geometry.projection import pose_to_keypoints_px
from forceopt.geometry.rotations import random_unitquat
from forceopt.viz import (
    BLANK_GREY,
    FINGER_COLOURS,
    KEYPOINT_COLOUR,
    FrameOverlay,
    blank_frame,
    draw_overlay,
    gif_bytes,
    overlays_for_sequence,
    rescale_px,
)
from tests.common import assert_close, rng


def _poses(gen, n):
    return np.concatenate([gen.normal([0.0, 0.0, 0.7], 0.05, (n, 3)), random_unitquat(n, gen)], axis=1)


def test_contacts_project_with_the_scaled_camera_and_zero_force_arrows_are_points():
    gen = rng(0)
    poses, contacts = _poses(gen, 4), gen.normal(0.0, 0.05, (5, 3))
    kp = gen.uniform(0, 1900, (4, 10, 2))
    ov = overlays_for_sequence(kp, poses, contacts, CAM, (224, 224), forces=np.zeros((3, 5, 3)))
    full = np.asarray(pose_to_keypoints_px(poses[:, :3], poses[:, 3:], contacts, CAM))
    # The scaled camera is the same distortion model with rescaled intrinsics: pixels scale exactly.
    for t in range(4):
        assert_close(ov[t].contacts_px, rescale_px(full[t], (1920, 1080), (224, 224)), atol=1e-9)
        assert_close(ov[t].keypoints_px, kp[t] * [224 / 1920, 224 / 1080], atol=1e-12)
    for t in range(3):
        assert_close(ov[t].force_tips_px, ov[t].contacts_px, atol=1e-9)
    assert ov[3].force_tips_px is None  # the last frame drives no transition


def test_force_arrow_points_along_the_projected_force():
    gen = rng(1)
    poses, contacts = _poses(gen, 2), gen.normal(0.0, 0.05, (5, 3))
    forces = np.zeros((1, 5, 3))
    forces[0, :, 0] = 2.0  # +x in the world (camera) frame: to the right in the image
    ov = overlays_for_sequence(np.full((2, 10, 2), np.nan), poses, contacts, CAM, (224, 224), forces=forces)
    d = ov[0].force_tips_px - ov[0].contacts_px
    assert (d[:, 0] > 0).all() and (np.abs(d[:, 1]) < np.abs(d[:, 0])).all()


def test_draw_overlay_colours_the_marked_pixels_only():
    frame = blank_frame(64, 48)
    ov = FrameOverlay(keypoints_px=np.array([[10.0, 10.0]] + [[np.nan, np.nan]] * 9),
                      contacts_px=np.array([[40.0, 30.0]] + [[np.nan, np.nan]] * 4))
    out = draw_overlay(frame, ov, radius=3)
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert tuple(out[30, 40]) == FINGER_COLOURS[0]            # filled thumb disc
    assert tuple(out[10, 13]) == KEYPOINT_COLOUR              # keypoint ring
    assert (out[0:3, 60:64] == frame[0:3, 60:64]).all()       # untouched elsewhere
    assert (frame == blank_frame(64, 48)).all()               # input not modified


def test_gif_has_one_image_per_frame():
    import imageio.v3 as iio

    frames = [blank_frame(8, 8) + i for i in range(3)]
    assert iio.imread(gif_bytes(frames, 10.0)).shape == (3, 8, 8, 3)


def test_zoom_box_is_square_inside_the_frame_and_holds_the_points():
    from forceopt.viz import overlay_bounds, zoom_box

    ov = [FrameOverlay(keypoints_px=np.array([[30.0, 40.0], [50.0, 45.0]] + [[np.nan, np.nan]] * 8)),
          FrameOverlay(keypoints_px=np.full((10, 2), np.nan), contacts_px=np.array([[200.0, 10.0]] * 5))]
    b = overlay_bounds(ov)
    assert b == (30.0, 10.0, 200.0, 45.0)
    x0, y0, x1, y1 = zoom_box(b, (224, 224))
    assert x1 - x0 == y1 - y0 and 0 <= x0 and 0 <= y0 and x1 <= 224 and y1 <= 224
    assert x0 <= 30 and y0 <= 10 and x1 >= 200 and y1 >= 45
    assert zoom_box(None, (64, 48)) == (0, 0, 64, 48)


def test_crop_moves_points_with_the_pixels():
    from forceopt.viz import crop_frame

    frame = blank_frame(100, 100)
    frame[60:64, 30:34] = (255, 0, 0)  # a red 4x4 block centred at (32, 62)
    ov = FrameOverlay(keypoints_px=np.array([[32.0, 62.0]] + [[np.nan, np.nan]] * 9))
    out, moved = crop_frame(frame, ov, (20, 40, 60, 80), 200)  # 40 px box -> 200 px: x5
    assert out.shape == (200, 200, 3)
    assert_close(moved.keypoints_px[0], [(32 - 20) * 5, (62 - 40) * 5], atol=1e-12)
    x, y = moved.keypoints_px[0].astype(int)
    assert tuple(out[y, x]) == (255, 0, 0)  # the point still sits on the red block


def _clip(gen, n=4):
    poses, contacts = _poses(gen, n), gen.normal(0.0, 0.03, (5, 3))
    kp = np.asarray(pose_to_keypoints_px(poses[:, :3], poses[:, 3:], gen.normal(0.0, 0.05, (10, 3)), CAM))
    return poses, contacts, kp


def test_auto_force_scale_keeps_the_longest_arrow_at_a_fixed_fraction_of_the_object():
    from forceopt.viz import ARROW_FRACTION, auto_force_scale, overlay_bounds

    gen = rng(3)
    poses, contacts, kp = _clip(gen)
    forces = gen.normal(0.0, 1.0, (3, 5, 3))
    lengths = []
    for mult in (0.01, 1.0, 300.0):  # 10 mN .. 300 N: the drawn arrows stay the same size
        scale = auto_force_scale(kp, poses, CAM, (224, 224), [(mult * forces, contacts)])
        ov = overlays_for_sequence(kp, poses, contacts, CAM, (224, 224), forces=mult * forces, force_scale=scale)
        longest = max(np.nanmax(np.linalg.norm(o.force_tips_px - o.contacts_px, axis=-1)) for o in ov[:3])
        lengths.append(longest)
    no_arrows = overlay_bounds(overlays_for_sequence(kp, poses, contacts, CAM, (224, 224)))
    side = max(no_arrows[2] - no_arrows[0], no_arrows[3] - no_arrows[1])
    assert_close(np.array(lengths), np.full(3, ARROW_FRACTION * side), rtol=0.02)


def test_ground_truth_arrows_are_dashed_with_hollow_heads_in_the_finger_colour():
    frame = blank_frame(120, 40)
    nan = [[np.nan, np.nan]] * 4
    ov = FrameOverlay(keypoints_px=np.full((10, 2), np.nan), true_contacts_px=np.array([[10.0, 20.0]] + nan),
                      true_tips_px=np.array([[110.0, 20.0]] + nan))
    out = draw_overlay(frame, ov, radius=4)
    shaft = [tuple(out[20, x]) == FINGER_COLOURS[0] for x in range(10, 85)]
    assert any(shaft) and not all(shaft)  # dashes and gaps
    assert tuple(out[20, 108]) == FINGER_COLOURS[0]  # the head's outline at the tip
    assert tuple(out[20, 103]) == (BLANK_GREY,) * 3  # ... hollow inside
    solid = draw_overlay(frame, FrameOverlay(np.full((10, 2), np.nan), ov.true_contacts_px, ov.true_tips_px), 4)
    assert all(tuple(solid[20, x]) == FINGER_COLOURS[0] for x in range(16, 110))  # the fit's: solid, filled


def test_legend_shows_every_finger_colour():
    from forceopt.viz import draw_legend

    out = draw_legend(blank_frame(448, 448))
    strip = out[-12:].reshape(-1, 3)
    for colour in FINGER_COLOURS:
        assert (strip == colour).all(axis=1).sum() > 20
    assert (out[:-12] == BLANK_GREY).all()
