"""Watertight, coloured composite meshes built from primitives (the stand-ins' construction kit).

A composite is a list of :class:`Part` (a closed primitive mesh and an RGBA colour). Their boolean
union (trimesh with the manifold3d engine, so the result is a single watertight manifold) is coloured
face by face after the part whose surface the face lies on, so renders show the parts — and hence the
pose — unambiguously. Keypoints are given approximately and snapped onto the union's surface.
All coordinates are metres in the assembly frame (the mesh frame before the COM shift).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from forceopt.errors import ForceoptError

Color = tuple[int, int, int, int]


@dataclass(frozen=True, eq=False)
class Part:
    """One closed primitive of a composite and its RGBA colour (0..255)."""

    mesh: trimesh.Trimesh
    color: Color


def _frame(center, axis) -> np.ndarray:
    """(4, 4) transform putting the local z axis along ``axis`` at ``center``."""
    T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], np.asarray(axis, float))
    T[:3, 3] = np.asarray(center, float)
    return T


def cylinder(radius: float, length: float, center, axis=(0.0, 0.0, 1.0), color: Color = (128, 128, 128, 255),
             sections: int = 48) -> Part:
    """Solid cylinder of ``radius`` and ``length`` (m) along ``axis`` centred at ``center`` (3,)."""
    mesh = trimesh.creation.cylinder(radius=radius, height=length, sections=sections,
                                     transform=_frame(center, axis))
    return Part(mesh, color)


def cone(radius: float, length: float, base_center, axis=(0.0, 0.0, 1.0),
         color: Color = (128, 128, 128, 255), sections: int = 48) -> Part:
    """Solid cone with its base disc (``radius``, m) at ``base_center`` and apex ``length`` m along ``axis``."""
    mesh = trimesh.creation.cone(radius=radius, height=length, sections=sections,
                                 transform=_frame(base_center, axis))
    return Part(mesh, color)


def box(extents, center, color: Color = (128, 128, 128, 255), rotation=None) -> Part:
    """Solid box of full ``extents`` (3,) m centred at ``center``; ``rotation`` (3, 3) optional."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = np.asarray(center, float)
    return Part(trimesh.creation.box(extents=np.asarray(extents, float), transform=T), color)


def sphere(radius: float, center, color: Color = (128, 128, 128, 255)) -> Part:
    """Solid sphere (icosphere, 3 subdivisions) of ``radius`` m at ``center``."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    mesh.apply_translation(np.asarray(center, float))
    return Part(mesh, color)


def union(parts: list[Part], name: str = "composite") -> trimesh.Trimesh:
    """Boolean union of the parts as one watertight mesh with per-face colours.

    Raises:
        ForceoptError: if the union is not a watertight volume (overlapping coplanar faces can do that).
    """
    if not parts:
        raise ForceoptError(f"{name}: a composite needs at least one part")
    merged = trimesh.boolean.union([p.mesh for p in parts], engine="manifold")
    merged.merge_vertices()
    if not merged.is_watertight or merged.volume <= 0:
        raise ForceoptError(f"{name}: union of {len(parts)} parts is not a watertight volume")
    # Colour each face after the part whose surface is nearest its centroid (0 for all but the
    # faces along intersection curves, which go to either neighbour).
    centres = merged.triangles_center
    dist = np.stack([np.abs(trimesh.proximity.signed_distance(p.mesh, centres)) for p in parts])
    owner = np.argmin(dist, axis=0)
    colors = np.array([p.color for p in parts], dtype=np.uint8)[owner]
    merged.visual = trimesh.visual.ColorVisuals(merged, face_colors=colors)
    return merged


def snap_to_surface(mesh: trimesh.Trimesh, points) -> np.ndarray:
    """(N, 3) the closest points on ``mesh``'s surface to ``points`` (N, 3), m."""
    closest, _, _ = trimesh.proximity.closest_point(mesh, np.asarray(points, float))
    return np.asarray(closest, float)
