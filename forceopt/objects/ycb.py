"""Loading the real YCB objects from DatasetForce's ``objects_16k`` folder.

Layout (DESIGN.md §6): ``<root>/<OBJECT>/google_16k/`` holds ``textured.urdf`` (optional),
``textured_big.obj`` and/or ``textured.obj``, and one ``*_keypoints.json`` = {"0".."9": [x, y, z]}
in the mesh's coordinates. The mesh file is the URDF's visual mesh when a URDF is present (with its
``scale``), else ``textured.obj``, else ``textured_big.obj``. Keypoints get the same scale as the mesh.
The mass comes from :data:`forceopt.objects.ycb_table.YCB_MASSES_KG`.
"""

from __future__ import annotations

import json
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from forceopt.errors import ForceoptError
from forceopt.objects.meshio import load_closed_mesh
from forceopt.objects.rigid import N_KEYPOINTS, RigidObject
from forceopt.objects.ycb_table import YCB_MASSES_KG

MAX_HANDHELD_SIZE_M = 1.0
"""A loaded mesh larger than this is probably in other units; we warn (the caller passes ``scale``)."""


def _mesh_from_urdf(urdf: Path, name: str) -> tuple[Path, float]:
    """The first visual mesh file of a URDF and its (uniform) scale."""
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise ForceoptError(f"{name}: malformed URDF {urdf}: {exc}") from None
    node = root.find(".//visual/geometry/mesh")
    if node is None:  # (an Element with no children is falsy, so no `or` here)
        node = root.find(".//mesh")
    if node is None or not node.get("filename"):
        raise ForceoptError(f"{name}: {urdf} names no mesh file")
    scale = np.array([float(s) for s in (node.get("scale") or "1 1 1").split()])
    if scale.size not in (1, 3) or not np.allclose(scale, scale.flat[0]):
        raise ForceoptError(f"{name}: {urdf}: only a uniform mesh scale is supported, got {scale.tolist()}")
    return urdf.parent / node.get("filename"), float(scale.flat[0])


def _find_mesh(folder: Path, name: str) -> tuple[Path, float]:
    urdf = folder / "textured.urdf"
    if urdf.is_file():
        return _mesh_from_urdf(urdf, name)
    for candidate in ("textured.obj", "textured_big.obj"):
        if (folder / candidate).is_file():
            return folder / candidate, 1.0
    raise ForceoptError(f"{name}: no textured.urdf, textured.obj or textured_big.obj in {folder}")


def read_keypoints_json(path: Path, name: str = "object") -> np.ndarray:
    """(10, 3) keypoints from a ``{"0".."9": [x, y, z]}`` JSON file, in the file's units."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ForceoptError(f"{name}: cannot read keypoints {path}: {exc}") from None
    expected = [str(i) for i in range(N_KEYPOINTS)]
    if not isinstance(data, dict) or sorted(data, key=str) != sorted(expected):
        got = len(data) if isinstance(data, (dict, list)) else type(data).__name__
        raise ForceoptError(f"{name}: {path}: expected keys '0'..'9' ({N_KEYPOINTS} keypoints), got {got}")
    try:
        kp = np.array([[float(v) for v in data[k]] for k in expected])
    except (TypeError, ValueError):
        raise ForceoptError(f"{name}: {path}: every keypoint must be a list of 3 numbers") from None
    if kp.shape != (N_KEYPOINTS, 3) or not np.isfinite(kp).all():
        raise ForceoptError(f"{name}: {path}: every keypoint must be 3 finite numbers")
    return kp


def load_ycb_object(objects_16k_root: str | Path, name: str, mass: float | None = None,
                    scale: float | None = None) -> RigidObject:
    """The real object ``name`` (e.g. "048_hammer") from a DatasetForce ``objects_16k`` folder.

    Args:
        objects_16k_root: the ``objects_16k`` folder.
        name: object folder name.
        mass: kg; default the YCB mass of ``name``.
        scale: file units -> m for mesh and keypoints; default the URDF's mesh scale (or 1).
    Returns:
        RigidObject in the object frame (mesh axes, origin at the COM), keypoints named kp0..kp9.
    """
    folder = Path(objects_16k_root) / name / "google_16k"
    if not folder.is_dir():
        raise ForceoptError(f"{name}: object folder not found: {folder}")
    if mass is None:
        if name not in YCB_MASSES_KG:
            raise ForceoptError(f"{name}: no known mass; pass mass= (known: {sorted(YCB_MASSES_KG)})")
        mass = YCB_MASSES_KG[name]
    mesh_path, file_scale = _find_mesh(folder, name)
    scale = file_scale if scale is None else float(scale)
    kp_files = sorted(folder.glob("*_keypoints.json")) or sorted(folder.parent.glob("*_keypoints.json"))
    if len(kp_files) != 1:
        raise ForceoptError(f"{name}: expected one *_keypoints.json in {folder}, found {len(kp_files)}")
    keypoints = read_keypoints_json(kp_files[0], name) * scale
    mesh = load_closed_mesh(mesh_path, "weld", scale, name)
    if mesh.extents.max() > MAX_HANDHELD_SIZE_M:
        warnings.warn(f"{name}: mesh is {mesh.extents.max():.2f} m across; wrong units? pass scale=",
                      stacklevel=2)
    return RigidObject.from_mesh(name, mesh, float(mass), keypoints,
                                 tuple(f"kp{i}" for i in range(N_KEYPOINTS)))
