"""Points on an object's surface: closest point, inward normal, projection.

Everything here is in the *object frame* (origin at the COM, axes of the mesh, metres). Normals point
*into* the object: a fingertip pushing on the surface applies a force with a positive component along
the inward normal (forceopt.wrench uses that convention).

Closest points come from trimesh's proximity query (an R-tree over the triangles), which is exact for a
triangle mesh. The normal of a point is its triangle's face normal; ``smooth=True`` interpolates the
vertex normals barycentrically instead, which varies continuously as a contact slides across triangles
(useful when contact points are optimised) at the price of not being exactly perpendicular to the face.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh

from forceopt.errors import ForceoptError, check_finite, check_shape


class SurfacePoints(NamedTuple):
    """Closest surface points of a query set (N queries).

    Attributes:
        points: (N, 3) closest points on the surface, object frame, m.
        normals: (N, 3) unit inward normals there, object frame.
        face_ids: (N,) int index of the triangle each point lies on.
        distances: (N,) unsigned distance from the query to its closest point, m.
    """

    points: np.ndarray
    normals: np.ndarray
    face_ids: np.ndarray
    distances: np.ndarray


def _mesh_of(obj) -> trimesh.Trimesh:
    mesh = getattr(obj, "mesh", obj)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ForceoptError(f"object: expected a RigidObject or trimesh.Trimesh, got {type(obj).__name__}")
    return mesh


def _as_points(points) -> tuple[np.ndarray, bool]:
    pts = np.asarray(points, dtype=float)
    single = pts.ndim == 1
    pts = np.atleast_2d(pts)
    check_shape("points", pts, (None, 3))
    check_finite("points", pts)
    return pts, single


def _smooth_normals(mesh: trimesh.Trimesh, points: np.ndarray, face_ids: np.ndarray) -> np.ndarray:
    """Barycentric interpolation of the (outward) vertex normals over each point's triangle."""
    tris = mesh.triangles[face_ids]
    bary = trimesh.triangles.points_to_barycentric(tris, points)
    vn = mesh.vertex_normals[mesh.faces[face_ids]]  # (N, 3 vertices, 3)
    n = np.einsum("nv,nvc->nc", bary, vn)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def closest_surface_points(obj, points, smooth: bool = False) -> SurfacePoints:
    """The surface point nearest to each query, with its inward normal.

    Args:
        obj: a RigidObject (its ``mesh`` is used) or a trimesh.Trimesh, object frame.
        points: (N, 3) query points, object frame, m (a single (3,) point is accepted).
        smooth: interpolate vertex normals instead of using the face normal (see module docstring).
    Returns:
        SurfacePoints with (N, ...) arrays (unbatched if a single point was given).
    """
    mesh = _mesh_of(obj)
    pts, single = _as_points(points)
    closest, dist, face_ids = trimesh.proximity.closest_point(mesh, pts)
    face_ids = np.asarray(face_ids, dtype=np.int64)
    if smooth:
        outward = _smooth_normals(mesh, closest, face_ids)
    else:
        outward = mesh.face_normals[face_ids]
    out = SurfacePoints(np.asarray(closest, float), -np.asarray(outward, float), face_ids,
                        np.asarray(dist, float))
    if single:
        return SurfacePoints(*(a[0] for a in out))
    return out


def inward_normals(obj, points, smooth: bool = False) -> np.ndarray:
    """(N, 3) unit inward normals, object frame, at the surface points closest to ``points`` (N, 3)."""
    return closest_surface_points(obj, points, smooth=smooth).normals


def project_to_surface(obj, points) -> np.ndarray:
    """(N, 3) the closest surface point of each query (N, 3), object frame, m."""
    return closest_surface_points(obj, points).points


def sample_surface(obj, n: int, rng: np.random.Generator, face_mask: np.ndarray | None = None) -> SurfacePoints:
    """``n`` points drawn uniformly by area from the surface (or from the faces where ``face_mask``
    (F,) bool is True), with their inward face normals; ``rng`` is the only source of randomness."""
    mesh = _mesh_of(obj)
    if n <= 0:
        raise ForceoptError(f"n: must be a positive number of samples, got {n}")
    areas = np.asarray(mesh.area_faces, float).copy()
    if face_mask is not None:
        mask = np.asarray(face_mask, bool)
        check_shape("face_mask", mask, (len(mesh.faces),))
        areas = np.where(mask, areas, 0.0)
    if areas.sum() <= 0:
        raise ForceoptError("face_mask: selects no surface area")
    # Hand-written instead of trimesh.sample.sample_surface, whose seeding goes through a global/int seed:
    # here every draw comes from the caller's Generator (STYLE.md, practice 14).
    face_ids = rng.choice(len(areas), size=n, p=areas / areas.sum())
    r = rng.random((n, 2))
    flip = r.sum(axis=1) > 1.0
    r[flip] = 1.0 - r[flip]
    tris = mesh.triangles[face_ids]
    pts = tris[:, 0] + r[:, :1] * (tris[:, 1] - tris[:, 0]) + r[:, 1:] * (tris[:, 2] - tris[:, 0])
    return SurfacePoints(pts, -mesh.face_normals[face_ids], face_ids.astype(np.int64), np.zeros(n))
