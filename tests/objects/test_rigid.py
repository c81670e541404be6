"""RigidObject construction: mass properties from the mesh, the open-mesh fallback."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from forceopt.errors import ForceoptError
from forceopt.objects import RigidObject
from tests.common import assert_close


def test_box_inertia_closed_form():
    a, b, c, m = 0.1, 0.2, 0.3, 0.5
    obj = RigidObject.box("box", (a, b, c), m)
    expected = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert_close(obj.inertia, expected, atol=1e-15, rtol=1e-12)


def test_open_mesh_falls_back_to_hull_with_warning():
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)  # one triangle missing
    assert not open_box.is_watertight
    with pytest.warns(UserWarning, match="not watertight"):
        obj = RigidObject.from_mesh("open", open_box, 0.5)
    # the hull of an open box is the closed box
    assert_close(obj.inertia, RigidObject.box("b", (0.1, 0.2, 0.3), 0.5).inertia, atol=1e-15, rtol=1e-9)


def test_bad_inputs():
    with pytest.raises(ForceoptError, match="mass"):
        RigidObject.box("b", (0.1, 0.1, 0.1), -1.0)
    with pytest.raises(ForceoptError, match="keypoints"):
        RigidObject.from_mesh("b", trimesh.creation.box(extents=(0.1, 0.1, 0.1)), 1.0, np.zeros((9, 3)))


def test_a_mesh_with_no_volume_is_one_line_not_a_zero_division():
    """A flat mesh (its convex hull flat too) has no mass distribution: a ForceoptError naming the object,
    which every command prints as one line (was: ZeroDivisionError in forceopt fit and learn.train)."""
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]],
                           faces=[[0, 1, 2], [1, 3, 2]])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy or trimesh warning lines before the one error line
        with pytest.raises(ForceoptError, match="flat: mesh encloses no volume"):
            RigidObject.from_mesh("flat", flat, 1.0)
