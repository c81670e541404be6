"""``forces_test.gif`` names its panels: the prediction on the left, the truth on the right (issue 24 §6)."""

from __future__ import annotations

import numpy as np

from forceopt import viz
from learn.training import gif_panels


def test_each_panel_of_the_force_gif_is_labelled():
    img = np.full((112, 112, 3), 40, np.uint8)
    empty = viz.FrameOverlay(keypoints_px=np.full((10, 2), np.nan))
    frame = gif_panels(img, empty, empty)
    assert frame.shape == (112, 224, 3)
    left, right = frame[:, :112], frame[:, 112:]
    corner = (slice(0, 14), slice(0, 60))
    plain = viz.draw_overlay(img, empty)
    # text in each corner, different text in the two: "predicted" and "true"
    assert (left[corner] != plain[corner]).any() and (right[corner] != plain[corner]).any()
    assert (left[corner] != right[corner]).any()
    assert (left[20:] == plain[20:]).all()  # the label only, nothing else drawn
    labelled = viz.draw_overlay(img, viz.FrameOverlay(keypoints_px=empty.keypoints_px, label="predicted"))
    assert (left == labelled).all()
