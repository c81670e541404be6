"""Synthetic grasps lie on the graspable surface, oppose thumb and fingers and can hold the object."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.conventions import default_gravity
from forceopt.data.synth.grasps import OPPOSITION_COS, holds_against_gravity, sample_grasp
from forceopt.data.synth.motions import place_motion
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.geometry.projection import pose_to_keypoints_px
from forceopt.objects.catalogue import get_object
from forceopt.objects.surface import closest_surface_points
from tests.common import assert_close, rng


@pytest.mark.parametrize("name", ["standin_048_hammer", "standin_006_mustard_bottle"])
def test_grasps_are_valid(name):
    obj = get_object(name)
    g = rng(11)
    for _ in range(3):
        grasp = sample_grasp(obj, g, mu=0.8, min_normal=0.2)
        surf = closest_surface_points(obj, grasp.contacts)
        assert surf.distances.max() < 1e-9  # on the surface
        assert_close(np.linalg.norm(grasp.normals, axis=1), np.ones(5), atol=1e-12)
        # inward: a step along the normal goes inside the (watertight) mesh
        assert obj.mesh.contains(grasp.contacts + 1e-3 * grasp.normals).all()
        assert (grasp.normals[1:] @ grasp.normals[0] < OPPOSITION_COS).all()  # thumb opposes the fingers
        if grasp.region >= 0:
            assert obj.grasp_regions[grasp.region].contains(surf.points).all()
        assert holds_against_gravity(obj, grasp, 0.8, 0.2)
        assert np.array_equal((grasp.contacts + obj.com_in_mesh) - obj.com_in_mesh, grasp.contacts)


def test_same_generator_state_same_grasp():
    obj = get_object("standin_048_hammer")
    a, b = sample_grasp(obj, rng(4)), sample_grasp(obj, rng(4))
    assert np.array_equal(a.contacts, b.contacts)


@pytest.mark.parametrize("kind", ["lift_place", "tilt_pour", "rotate", "shake", "slide"])
def test_motions_start_at_rest_and_stay_in_view(kind):
    obj = get_object("standin_005_tomato_soup_can")
    _, traj = place_motion(obj, kind, 40, 30, DATASETFORCE_CAMERA, np.array(default_gravity()),
                           (0.55, 0.9), rng(2))
    assert np.abs(traj.velocities[0]).max() < 1e-3 and np.abs(traj.omegas[0]).max() < 1e-2
    assert (0.4 < traj.positions[:, 2]).all() and (traj.positions[:, 2] < 1.1).all()
    px = pose_to_keypoints_px(traj.positions, traj.quats, obj.keypoints, DATASETFORCE_CAMERA)
    assert DATASETFORCE_CAMERA.in_image(px).all()
    assert_close(np.linalg.norm(traj.quats, axis=1), np.ones(40), atol=1e-12)
