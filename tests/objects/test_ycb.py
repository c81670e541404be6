"""YCB loader on hand-written fixtures in the DatasetForce objects_16k layout, and its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from forceopt.errors import ForceoptError
from forceopt.objects import get_object, load_ycb_object
from tests.common import assert_close

EXTENTS = np.array([0.06, 0.08, 0.10])
OFFSET = np.array([0.01, -0.02, 0.03])  # the mesh's origin is not its COM
KP = [[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, -0.04, 0.0], [0.0, 0.0, 0.05],
      [0.0, 0.0, -0.05], [0.03, 0.04, 0.05], [-0.03, -0.04, -0.05], [0.03, -0.04, 0.05], [-0.03, 0.04, 0.05]]


def _write_object(root, name="048_hammer", kp=None, urdf_scale=None, kp_text=None):
    folder = root / name / "google_16k"
    folder.mkdir(parents=True)
    mesh = trimesh.creation.box(extents=EXTENTS)
    scale = 1.0 if urdf_scale is None else urdf_scale
    mesh.apply_translation(OFFSET)
    mesh.apply_scale(1.0 / scale)  # file units
    if urdf_scale is None:
        mesh.export(folder / "textured.obj")
    else:
        mesh.export(folder / "textured_big.obj")
        (folder / "textured.urdf").write_text(
            f'<robot name="x"><link name="l"><visual><geometry><mesh filename="textured_big.obj" '
            f'scale="{scale} {scale} {scale}"/></geometry></visual></link></robot>')
    pts = (np.asarray(KP) + OFFSET) / scale if kp is None else kp
    text = kp_text if kp_text is not None else json.dumps({str(i): list(map(float, v)) for i, v in enumerate(pts)})
    (folder / f"{name}_keypoints.json").write_text(text)
    return folder


def test_loads_box_with_keypoints_and_mass(tmp_path):
    _write_object(tmp_path)
    obj = load_ycb_object(tmp_path, "048_hammer")
    assert obj.mass == pytest.approx(0.665)
    assert_close(obj.mesh.extents, EXTENTS, atol=1e-12)
    assert_close(obj.com_in_mesh, OFFSET, atol=1e-12, what="COM in mesh coordinates")
    assert_close(obj.keypoints, np.asarray(KP), atol=1e-12, what="keypoints in the object (COM) frame")
    m = 0.665
    a, b, c = EXTENTS
    assert_close(obj.inertia, m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b]), atol=1e-15,
                 rtol=1e-9)
    assert get_object("048_hammer", objects_root=tmp_path) is get_object("048_hammer", objects_root=tmp_path)


def test_urdf_scale_applies_to_mesh_and_keypoints(tmp_path):
    _write_object(tmp_path, urdf_scale=0.2)
    obj = load_ycb_object(tmp_path, "048_hammer")
    assert_close(obj.mesh.extents, EXTENTS, atol=1e-12)
    assert_close(obj.keypoints, np.asarray(KP), atol=1e-12)


@pytest.mark.parametrize("case,match", [
    ("no_folder", "object folder not found"),
    ("no_mesh", "no textured.urdf"),
    ("no_keypoints", r"expected one \*_keypoints.json"),
    ("malformed", "cannot read keypoints"),
    ("nine", r"expected keys '0'..'9'"),
    ("not_numbers", "list of 3 numbers"),
    ("two_coords", "3 finite numbers"),
    ("unknown_mass", "no known mass"),
])
def test_errors(tmp_path, case, match):
    name = "999_widget" if case == "unknown_mass" else "048_hammer"
    kp_text = {"malformed": "{not json", "nine": json.dumps({str(i): [0, 0, 0] for i in range(9)}),
               "not_numbers": json.dumps({str(i): ["a", 0, 0] for i in range(10)}),
               "two_coords": json.dumps({str(i): [0, 0] for i in range(10)})}.get(case)
    if case != "no_folder":
        folder = _write_object(tmp_path, name=name, kp_text=kp_text)
        if case == "no_mesh":
            (folder / "textured.obj").unlink()
        if case == "no_keypoints":
            (folder / f"{name}_keypoints.json").unlink()
    with pytest.raises(ForceoptError, match=match):
        load_ycb_object(tmp_path, name)
