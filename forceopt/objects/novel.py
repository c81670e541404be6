"""Novel objects, held out for few-shot experiments: meshes shipped inside pybullet_data.

Each is rescaled to a plausible real size (its largest bounding extent, m) and given a plausible mass
(kg, uniform density); these are our estimates, not measurements. Texture seams make the shipped
visual meshes open, so vertices are merged by position (ignoring UVs) to recover a closed surface;
convex-decomposition files (VHACD) are joined by boolean union. Faces are coloured by the octant of
their centroid in the object frame, so a render shows the pose. Keypoints are 10 well-spread surface
vertices (farthest-point sampling), named ``kp0`` .. ``kp9``; the whole surface is graspable.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet_data
import trimesh

from forceopt.errors import ForceoptError
from forceopt.objects.meshio import load_closed_mesh
from forceopt.objects.rigid import RigidObject

NOVEL_PREFIX = "novel_"


@dataclass(frozen=True)
class NovelSpec:
    """How to turn one pybullet_data file into an object.

    Attributes:
        path: file relative to ``pybullet_data.getDataPath()``.
        size: target largest bounding extent, m.
        mass: kg.
        assemble: "merge" (weld a visual mesh's seams) or "union" (union the convex pieces).
    """

    path: str
    size: float
    mass: float
    assemble: Literal["merge", "union"] = "merge"


NOVEL_SPECS: dict[str, NovelSpec] = {
    "novel_duck": NovelSpec("duck.obj", 0.10, 0.060),  # rubber-duck size
    "novel_teddy": NovelSpec("teddy2_VHACD_CHs.obj", 0.25, 0.200, "union"),  # small plush toy
    "novel_torus": NovelSpec("torus/torus_textured.obj", 0.12, 0.150),  # ring toy
    "novel_soccerball": NovelSpec("soccerball.obj", 0.22, 0.430),  # FIFA size 5 ball
    "novel_mug": NovelSpec("objects/mug_col.obj", 0.122, 0.350, "union"),  # ceramic mug (already m)
    "novel_bunny": NovelSpec("bunny.obj", 0.15, 0.300),  # ceramic figurine
}

OCTANT_COLORS = np.array([
    [230, 25, 75, 255], [60, 180, 75, 255], [255, 225, 25, 255], [0, 130, 200, 255],
    [245, 130, 48, 255], [145, 30, 180, 255], [70, 240, 240, 255], [240, 50, 230, 255],
], dtype=np.uint8)


def octant_colors(mesh: trimesh.Trimesh) -> np.ndarray:
    """(F, 4) uint8 RGBA per face after the sign pattern of its centroid's (x, y, z), object frame."""
    c = mesh.triangles_center > 0
    return OCTANT_COLORS[c[:, 0] * 4 + c[:, 1] * 2 + c[:, 2]]


def build_novel(name: str) -> RigidObject:
    """The novel object ``name`` (a key of :data:`NOVEL_SPECS`) as a RigidObject, object frame at its COM."""
    spec = NOVEL_SPECS[name]
    path = Path(pybullet_data.getDataPath()) / spec.path
    if not path.exists():
        raise ForceoptError(f"{name}: pybullet_data lacks {spec.path}")
    mesh = load_closed_mesh(path, "union" if spec.assemble == "union" else "weld", name=name)
    mesh.apply_scale(spec.size / float(mesh.extents.max()))
    obj = RigidObject.from_mesh(name, mesh, spec.mass)
    obj.mesh.visual = trimesh.visual.ColorVisuals(obj.mesh, face_colors=octant_colors(obj.mesh))
    return obj
