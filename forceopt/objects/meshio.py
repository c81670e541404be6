"""Reading mesh files as closed surfaces suitable for mass properties.

Scanned and textured meshes (YCB, pybullet_data) are usually closed in space but stored with texture
seams: a vertex is duplicated wherever its UV coordinates differ, which makes the mesh look open to
trimesh, so its volume and inertia are undefined. :func:`load_closed_mesh` welds vertices by position
only (discarding the texture) and repairs the winding; convex-decomposition files are joined with a
boolean union instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from forceopt.errors import ForceoptError


def load_closed_mesh(path: str | Path, how: Literal["weld", "union"] = "weld", scale: float = 1.0,
                     name: str = "mesh") -> trimesh.Trimesh:
    """Load a mesh file as one triangle mesh, metres.

    Args:
        path: OBJ/STL/PLY/... file.
        how: "weld" (merge vertices by position, 1e-6 of the file's units) or "union" (boolean union
            of the closed pieces of a convex decomposition; requires every piece to be closed).
        scale: multiplies the file's coordinates (file units -> m).
    Returns:
        the mesh, watertight when the file's surface is closed (callers check ``is_watertight``).
    """
    path = Path(path)
    if not path.is_file():
        raise ForceoptError(f"{name}: mesh file not found: {path}")
    try:
        raw = trimesh.load(path, force="mesh", process=how == "union")
    except (ValueError, KeyError, IndexError, OSError) as exc:  # what trimesh raises on bad files
        raise ForceoptError(f"{name}: cannot read mesh {path}: {exc}") from None
    if not isinstance(raw, trimesh.Trimesh) or len(raw.faces) == 0:
        raise ForceoptError(f"{name}: {path} holds no triangle mesh")
    if how == "union":
        # the pieces are closed already; rounding their vertices could break thin ones, so no weld
        mesh = trimesh.boolean.union(raw.split(only_watertight=False), engine="manifold")
    else:
        # As written first (no merging at all): a mesh written with full precision (the generator's)
        # is closed as it is, and merging would fuse its distinct vertices closer than 1e-8 (the
        # teddy has some: welded, it read back open, with convex-hull mass properties 11 % off).
        mesh = trimesh.Trimesh(np.asarray(raw.vertices), np.asarray(raw.faces), process=False)
        if not mesh.is_watertight:  # seams duplicated per texture coordinate (YCB): weld by position
            mesh = trimesh.Trimesh(np.asarray(raw.vertices), np.asarray(raw.faces), process=True)
            mesh.merge_vertices(digits_vertex=6)
        trimesh.repair.fix_normals(mesh)
    mesh.apply_scale(float(scale))
    return mesh
