"""Visibility (self-occlusion by ray casts, fingertip spheres, image bounds) and the noise model."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.data.synth.annotate import AnnotationNoise, add_noise, project_visible
from forceopt.data.synth.render import Renderer
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.objects.rigid import RigidObject
from tests.common import assert_close, rng

IDENTITY = np.array([[0.0, 0.0, 0.0, 1.0]])


def _box():
    return RigidObject.box("box", [0.1, 0.1, 0.1], 0.5)


def test_far_face_hidden_near_face_visible():
    box = _box()
    pos = np.array([[0.0, 0.0, 0.6]])  # box centre 0.6 m in front; near face at z = 0.55
    pts = np.array([[0.0, 0.0, -0.05],    # centre of the near face (towards the camera): visible
                    [0.02, 0.03, 0.05],   # on the far face: hidden behind the box
                    [0.05, 0.0, 0.0],     # on a side face, seen edge-on from the camera: the ray
                    [-0.05, 0.01, 0.0]])  # passes through the box -> hidden
    px, vis = project_visible(box, pos, IDENTITY, pts, DATASETFORCE_CAMERA)
    assert vis.tolist() == [[True, False, False, False]]
    assert np.isnan(px[0, 1:]).all()
    # moved far to the right, the +x side face is hidden and the -x side face turns to the camera
    px, vis = project_visible(box, np.array([[-0.3, 0.0, 0.6]]), IDENTITY, pts, DATASETFORCE_CAMERA)
    assert vis.tolist() == [[True, False, True, False]]


def test_out_of_frame_and_behind_camera_are_invisible():
    box = _box()
    pts = np.array([[0.0, 0.0, -0.05]])
    for p in ([3.0, 0.0, 0.6], [0.0, 0.0, -0.6]):
        _, vis = project_visible(box, np.array([p]), IDENTITY, pts, DATASETFORCE_CAMERA)
        assert not vis.any()


def test_fingertip_sphere_occludes_a_keypoint_but_not_itself():
    box = _box()
    pos = np.array([[0.0, 0.0, 0.6]])
    kp = np.array([[0.0, 0.0, -0.05], [0.03, 0.03, -0.05]])
    tip = np.array([[0.0, 0.0, -0.06]])  # sphere of radius 1 cm resting on the near face over kp 0
    _, vis = project_visible(box, pos, IDENTITY, kp, DATASETFORCE_CAMERA, tip, 0.01)
    assert vis.tolist() == [[False, True]]
    _, vis = project_visible(box, pos, IDENTITY, kp[:1], DATASETFORCE_CAMERA, tip, 0.01,
                             own_sphere=np.array([0]))
    assert vis.tolist() == [[True]]


def test_noise_model_statistics():
    n = 20000
    px = np.full((n, 1, 2), 500.0)
    vis = np.ones((n, 1), bool)
    noisy, v = add_noise(px, vis, AnnotationNoise(noise_px=3.0), DATASETFORCE_CAMERA, rng(0))
    assert v.all()
    assert abs(np.std(noisy - px) - 3.0) < 0.1
    _, v = add_noise(px, vis, AnnotationNoise(drop_prob=0.2), DATASETFORCE_CAMERA, rng(1))
    assert abs((~v).mean() - 0.2) < 0.02
    out, v = add_noise(px, vis, AnnotationNoise(outlier_prob=0.1, outlier_px=100.0), DATASETFORCE_CAMERA, rng(2))
    d = np.linalg.norm(out - px, axis=-1)[v]
    assert abs((d > 0).mean() - 0.1) < 0.02 and d.max() <= 100.0 + 1e-9 and d[d > 0].min() >= 50.0 - 1e-9
    same, _ = add_noise(px, vis, AnnotationNoise(), DATASETFORCE_CAMERA, rng(3))
    assert_close(same, px, what="no noise")


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.08, -0.05)])
def test_render_is_the_scaled_pinhole_of_the_camera(offset):
    """A small box renders where the (undistorted) pinhole of camera.scaled(224, 224) puts it."""
    box = RigidObject.box("cube", [0.02, 0.02, 0.02], 0.1)
    pos = np.array([offset[0], offset[1], 0.5])
    with Renderer(box, DATASETFORCE_CAMERA, 224) as r:
        img = r.render(pos, IDENTITY[0], None)
    dark = img.astype(int).sum(-1) < 600  # the grey cube on the light background
    ys, xs = np.nonzero(dark)
    cam = DATASETFORCE_CAMERA.scaled(224, 224)
    u = cam.fx * pos[0] / pos[2] + cam.cx
    v = cam.fy * pos[1] / pos[2] + cam.cy
    # pixel centres sit at integer + 0.5 in the pinhole's continuous coordinates
    assert abs(xs.mean() + 0.5 - u) < 1.0 and abs(ys.mean() + 0.5 - v) < 1.0
