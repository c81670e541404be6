"""Closest surface points and inward normals against closed forms on a box and a sphere."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from forceopt.errors import ForceoptError
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import (
    closest_surface_points,
    inward_normals,
    project_to_surface,
    sample_surface,
)
from tests.common import assert_close, rng


def test_box_faces_closed_form():
    box = RigidObject.box("box", [0.2, 0.4, 0.6], 1.0)
    q = np.array([[0.3, 0.0, 0.0], [0.0, -0.15, 0.0], [0.01, 0.02, 0.5]])  # outside, inside, outside
    s = closest_surface_points(box, q)
    assert_close(s.points, [[0.1, 0.0, 0.0], [0.0, -0.2, 0.0], [0.01, 0.02, 0.3]], atol=1e-12)
    assert_close(s.normals, [[-1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=1e-12)
    assert_close(s.distances, [0.2, 0.05, 0.2], atol=1e-12)


def test_sphere_normals_point_to_centre():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    pts = rng(0).normal(size=(50, 3))
    s = closest_surface_points(mesh, pts, smooth=True)
    assert_close(np.linalg.norm(s.points, axis=1), np.full(50, 0.1), atol=2e-4)
    cosang = np.einsum("ni,ni->n", s.normals, -s.points / np.linalg.norm(s.points, axis=1, keepdims=True))
    assert cosang.min() > 0.999
    assert_close(project_to_surface(mesh, s.points), s.points, atol=1e-12, what="idempotent")
    assert inward_normals(mesh, pts[0]).shape == (3,)


def test_sample_surface_is_on_surface_and_seeded():
    box = RigidObject.box("box", [0.2, 0.4, 0.6], 1.0)
    a = sample_surface(box, 100, rng(5))
    b = sample_surface(box, 100, rng(5))
    assert_close(a.points, b.points, what="same seed")
    back = closest_surface_points(box, a.points)
    assert back.distances.max() < 1e-12
    assert_close(back.normals, a.normals, atol=1e-12)
    top = box.mesh.face_normals[:, 2] > 0.9
    c = sample_surface(box, 20, rng(1), face_mask=top)
    assert_close(c.points[:, 2], np.full(20, 0.3), atol=1e-12)


def test_bad_points_raise():
    box = RigidObject.box("box", [0.2, 0.4, 0.6], 1.0)
    with pytest.raises(ForceoptError, match="points"):
        closest_surface_points(box, np.zeros((3, 2)))
    with pytest.raises(ForceoptError, match="points"):
        closest_surface_points(box, np.full((1, 3), np.nan))
