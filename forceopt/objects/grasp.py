"""Graspable regions of an object: where a synthetic hand may put its fingertips.

A :class:`GraspRegion` is a capped cylinder (a "capsule without caps") in the object frame: the handle
of a hammer, pitcher, skillet or drill, the body of a can or bottle. A surface point is graspable when
it lies inside one of the object's regions. This keeps the description tiny and mesh-independent (it
survives remeshing and scaling) while being precise enough for a contact sampler.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from forceopt.errors import ForceoptError, check_finite, check_positive, check_shape

GraspKind = Literal["handle", "body"]


@dataclass(frozen=True, eq=False)
class GraspRegion:
    """A cylinder of graspable surface, object frame.

    Attributes:
        center: (3,) centre of the cylinder's axis segment, object frame, m.
        axis: (3,) unit direction of the axis, object frame.
        half_length: half the segment length along ``axis``, m.
        radius: points within this distance of the axis count, m (make it a little larger than the
            part's own radius so its surface is inside).
        kind: "handle" (a part meant to be held) or "body" (the main body, e.g. of a can).
    """

    center: np.ndarray
    axis: np.ndarray
    half_length: float
    radius: float
    kind: GraspKind = "body"

    def __post_init__(self):
        center = np.asarray(self.center, dtype=float)
        axis = np.asarray(self.axis, dtype=float)
        check_shape("grasp region center", center, (3,))
        check_shape("grasp region axis", axis, (3,))
        check_finite("grasp region center", center)
        check_finite("grasp region axis", axis)
        n = float(np.linalg.norm(axis))
        if n < 1e-9:
            raise ForceoptError("grasp region axis: must be a non-zero vector")
        check_positive("grasp region half_length", float(self.half_length))
        check_positive("grasp region radius", float(self.radius))
        if self.kind not in ("handle", "body"):
            raise ForceoptError(f"grasp region kind: expected 'handle' or 'body', got {self.kind!r}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "axis", axis / n)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the object-frame points (N, 3), m, lie inside the cylinder."""
        d = np.asarray(points, dtype=float) - self.center
        along = d @ self.axis
        radial = np.linalg.norm(d - along[:, None] * self.axis, axis=1)
        return (np.abs(along) <= self.half_length) & (radial <= self.radius)

    def translated(self, offset: np.ndarray) -> GraspRegion:
        """The same region moved by ``offset`` (3,) m (e.g. into a COM-centred frame)."""
        return GraspRegion(self.center + np.asarray(offset, float), self.axis, self.half_length,
                           self.radius, self.kind)


def graspable_face_mask(mesh: trimesh.Trimesh, regions: tuple[GraspRegion, ...]) -> np.ndarray:
    """(F,) bool: faces of ``mesh`` whose centroid lies in any of ``regions`` (object frame)."""
    mask = np.zeros(len(mesh.faces), dtype=bool)
    for region in regions:
        mask |= region.contains(mesh.triangles_center)
    return mask


def sample_grasp_points(mesh: trimesh.Trimesh, regions: tuple[GraspRegion, ...], n: int,
                        rng: np.random.Generator, max_rounds: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform random surface points inside the regions, and their outward normals.

    Points are drawn area-uniformly over the whole surface and those outside every region are
    rejected (exact, unlike a per-face test: a large face can straddle a region's boundary).

    Args:
        mesh: object-frame surface, m.
        regions: where the hand may touch; empty means the whole surface.
        n: number of points.
        rng: the only source of randomness.
    Returns:
        points (n, 3) object frame, m, on the surface; normals (n, 3) unit *inward* face normals
        (the project's convention, as :mod:`forceopt.objects.surface`: a pushing fingertip's force
        has a positive component along them).
    """
    if not isinstance(rng, np.random.Generator):
        raise ForceoptError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    n = int(n)
    area = mesh.area_faces / mesh.area_faces.sum()
    pts_out, nrm_out, have = [], [], 0
    for _ in range(max_rounds):
        m = max(4 * (n - have), 64)
        faces = rng.choice(len(area), size=m, p=area)
        r1, r2 = np.sqrt(rng.random(m)), rng.random(m)  # uniform barycentrics (square-root trick)
        tri = mesh.triangles[faces]
        pts = ((1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1]
               + (r1 * r2)[:, None] * tri[:, 2])
        keep = np.zeros(m, dtype=bool) if regions else np.ones(m, dtype=bool)
        for region in regions:
            keep |= region.contains(pts)
        pts_out.append(pts[keep])
        nrm_out.append(-mesh.face_normals[faces[keep]])  # trimesh's face normals point outward
        have += int(keep.sum())
        if have >= n:
            return np.concatenate(pts_out)[:n], np.concatenate(nrm_out)[:n]
    raise ForceoptError(f"grasp regions: too little surface inside them to draw {n} points")
