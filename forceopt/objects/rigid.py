"""The rigid object: mesh, mass, inertia, centre of mass and semantic keypoints.

Frames: the *object frame* has the axes of the source mesh and its origin at the centre of mass (COM),
so the state's position is the COM (DESIGN.md §4). ``com_in_mesh`` remembers where that COM sits in the
source mesh's own coordinates, which is what the authors' files (URDF, keypoints JSON) use.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from forceopt.errors import ForceoptError, check_finite, check_positive, check_shape

N_KEYPOINTS = 10


@dataclass(frozen=True, eq=False)
class RigidObject:
    """A rigid body as the simulator and the camera see it.

    Attributes:
        name: identifier, e.g. ``"048_hammer"`` or ``"standin_048_hammer"``.
        mesh: watertight (or hull-backed) surface in the object frame, metres.
        mass: kg.
        inertia: (3, 3) body-frame inertia tensor about the COM, kg·m² (symmetric, positive definite).
        keypoints: (10, 3) semantic keypoints in the object frame, metres.
        keypoint_names: one name per keypoint ("handle_end", "spout", ...).
        com_in_mesh: (3,) COM in the source mesh's coordinates; ``x_mesh = x_object + com_in_mesh``.
        grasp_regions: where a hand may hold it (object frame), see :mod:`forceopt.objects.grasp`;
            empty means anywhere on the surface.
    """

    name: str
    mesh: trimesh.Trimesh
    mass: float
    inertia: np.ndarray
    keypoints: np.ndarray
    keypoint_names: tuple[str, ...] = ()
    com_in_mesh: np.ndarray = field(default_factory=lambda: np.zeros(3))
    grasp_regions: tuple = ()

    def __post_init__(self):
        check_positive(f"{self.name}: mass", float(self.mass))
        check_shape(f"{self.name}: inertia", self.inertia, (3, 3))
        check_finite(f"{self.name}: inertia", self.inertia)
        if not np.allclose(self.inertia, self.inertia.T, atol=1e-12 * max(1.0, np.abs(self.inertia).max())):
            raise ForceoptError(f"{self.name}: inertia must be symmetric")
        if np.linalg.eigvalsh(self.inertia).min() <= 0:
            raise ForceoptError(f"{self.name}: inertia must be positive definite")
        check_shape(f"{self.name}: keypoints", self.keypoints, (N_KEYPOINTS, 3))
        check_finite(f"{self.name}: keypoints", self.keypoints)
        if self.keypoint_names and len(self.keypoint_names) != N_KEYPOINTS:
            raise ForceoptError(
                f"{self.name}: keypoint_names: expected {N_KEYPOINTS} names, got {len(self.keypoint_names)}"
            )

    # ------------------------------------------------------------------ derived quantities
    def principal_inertia(self) -> tuple[np.ndarray, np.ndarray]:
        """Principal moments (3,) kg·m² and axes R (3, 3), columns in the object frame, det R = +1,
        such that ``inertia = R @ diag(moments) @ R.T``."""
        moments, axes = np.linalg.eigh(self.inertia)
        if np.linalg.det(axes) < 0:
            axes[:, 2] *= -1
        return moments, axes

    @property
    def inertia_inv(self) -> np.ndarray:
        """(3, 3) inverse body-frame inertia, 1/(kg·m²)."""
        return np.linalg.inv(self.inertia)

    def with_mass(self, mass: float) -> RigidObject:
        """Same shape and density distribution, another total mass (inertia scales linearly)."""
        check_positive(f"{self.name}: mass", float(mass))
        s = float(mass) / float(self.mass)
        return replace(self, mass=float(mass), inertia=self.inertia * s)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_mesh(
        cls,
        name: str,
        mesh: trimesh.Trimesh,
        mass: float,
        keypoints_mesh: np.ndarray | None = None,
        keypoint_names: tuple[str, ...] = (),
    ) -> RigidObject:
        """Build from a surface mesh in its own coordinates, uniform density for the given mass.

        Args:
            mesh: triangle mesh, metres, in the mesh's own frame.
            mass: kg.
            keypoints_mesh: (10, 3) keypoints in mesh coordinates; if None, 10 well-spread surface
                vertices are chosen deterministically (farthest-point sampling).
        A mesh that is not watertight has no well-defined volume; its convex hull is used for the
        mass properties instead, with a warning.
        """
        check_positive(f"{name}: mass", float(mass))
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ForceoptError(f"{name}: mesh must be a non-empty triangle mesh")
        body = mesh
        with np.errstate(divide="ignore", invalid="ignore"):  # a flat mesh's mass properties divide by 0
            closed = mesh.is_watertight and mesh.volume > 0
            if not closed:
                body = mesh.convex_hull
            volume = float(body.volume)
        if not (np.isfinite(volume) and volume > 0):  # flat or degenerate: even its hull is empty
            raise ForceoptError(f"{name}: mesh encloses no volume (flat or degenerate, and so is its convex "
                                "hull), so it has no mass distribution")
        if not closed:
            warnings.warn(f"{name}: mesh is not watertight; using its convex hull for mass properties",
                          stacklevel=2)
        body = body.copy()
        body.density = float(mass) / float(body.volume)
        com = np.asarray(body.center_mass, dtype=float)
        inertia = np.asarray(body.moment_inertia, dtype=float)  # about the COM, mesh axes
        inertia = 0.5 * (inertia + inertia.T)
        obj_mesh = mesh.copy()
        obj_mesh.apply_translation(-com)
        if keypoints_mesh is None:
            kp = farthest_point_sample(obj_mesh.vertices, N_KEYPOINTS)
            if not keypoint_names:
                keypoint_names = tuple(f"kp{i}" for i in range(N_KEYPOINTS))
        else:
            kp = np.asarray(keypoints_mesh, dtype=float)
            check_shape(f"{name}: keypoints", kp, (N_KEYPOINTS, 3))
            kp = kp - com
        return cls(name, obj_mesh, float(mass), inertia, kp, tuple(keypoint_names), com)

    @classmethod
    def from_file(cls, name: str, path: str | Path, mass: float, scale: float = 1.0,
                  keypoints_mesh: np.ndarray | None = None) -> RigidObject:
        """Load a mesh file (OBJ/STL/...; ``scale`` converts its units to metres)."""
        path = Path(path)
        if not path.exists():
            raise ForceoptError(f"{name}: mesh file not found: {path}")
        loaded = trimesh.load(path, force="mesh", process=True)
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ForceoptError(f"{name}: {path} holds no triangle mesh")
        loaded.apply_scale(scale)
        return cls.from_mesh(name, loaded, mass, keypoints_mesh)

    @classmethod
    def box(cls, name: str, extents, mass: float) -> RigidObject:
        """Axis-aligned box centred at the origin; ``extents`` (3,) full side lengths, m."""
        return cls.from_mesh(name, trimesh.creation.box(extents=np.asarray(extents, float)), mass)

    @classmethod
    def cylinder(cls, name: str, radius: float, height: float, mass: float) -> RigidObject:
        """Cylinder along the object z axis, centred at the origin; m, kg."""
        return cls.from_mesh(name, trimesh.creation.cylinder(radius=radius, height=height, sections=48), mass)


def farthest_point_sample(points: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) subset of ``points`` (M, 3) spread by greedy farthest-point sampling, deterministic
    (starts from the point farthest from the centroid)."""
    pts = np.asarray(points, float)
    chosen = [int(np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(n - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    return pts[chosen].copy()
