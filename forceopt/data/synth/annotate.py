"""Synthetic annotations: what a careful annotator would have clicked, from the true states.

Keypoints (and fingertips) are projected with the *distorted* camera at its full resolution
(1920×1080), like DatasetForce's. A point is visible when
    * it is in front of the camera and projects inside the image, and
    * the ray from the camera centre to it meets nothing first: not the object's own mesh (trimesh ray
      casts, in the object frame; a hit closer than ``OCCLUSION_EPS`` before the point is the point's
      own surface), and not a fingertip sphere (radius ``fingertip_radius`` centred on each contact
      point, as rendered; a fingertip is not occluded by its own sphere).
Then the noise model (:class:`AnnotationNoise`) perturbs the visible ones: Gaussian pixel noise, points
left unannotated (dropped), rare outliers; a point pushed out of the image becomes invisible.
Invisible points hold NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.geometry.camera import Camera
from forceopt.geometry.projection import object_to_world
from forceopt.objects.rigid import RigidObject

OCCLUSION_EPS = 2e-3  # m: hits this close before a surface point are that point's own surface


@dataclass(frozen=True)
class AnnotationNoise:
    """Annotation noise, px at 1920×1080 and probabilities per point and frame.

    Attributes:
        noise_px: σ of the isotropic Gaussian pixel noise.
        drop_prob: a visible point is left unannotated (invisible) with this probability.
        outlier_prob: an annotated point is displaced by ``outlier_px/2 .. outlier_px`` in a random
            direction with this probability.
        outlier_px: outlier magnitude.
    """

    noise_px: float = 0.0
    drop_prob: float = 0.0
    outlier_prob: float = 0.0
    outlier_px: float = 80.0


def _mesh_occluded(obj: RigidObject, positions: np.ndarray, quats: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(N, M) bool: the segment camera centre -> world point (N, M, 3) crosses the mesh first."""
    n, m = world.shape[:2]
    R = Rotation.from_quat(quats).as_matrix()  # (N, 3, 3)
    origins = np.repeat(-np.einsum("nji,nj->ni", R, positions), m, axis=0)  # camera centre, object frame
    targets = np.einsum("nji,nmj->nmi", R, world - positions[:, None]).reshape(-1, 3)
    seg = targets - origins
    length = np.linalg.norm(seg, axis=1)
    dirs = seg / length[:, None]
    locs, ray_idx, _ = obj.mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    first = np.full(n * m, np.inf)
    if len(locs):
        dist = np.einsum("ij,ij->i", locs - origins[ray_idx], dirs[ray_idx])
        np.minimum.at(first, ray_idx, dist)
    return (first < length - OCCLUSION_EPS).reshape(n, m)


def _sphere_occluded(world: np.ndarray, centres: np.ndarray, radius: float,
                     own: np.ndarray | None = None) -> np.ndarray:
    """(N, M) bool: the segment camera centre -> world point (N, M, 3) enters a sphere (N, S, 3) first.
    ``own`` (M,) int: index of the point's own sphere, ignored (-1: none)."""
    length = np.linalg.norm(world, axis=-1)  # (N, M)
    d = world / length[..., None]
    t_c = np.einsum("nmi,nsi->nms", d, centres)  # along-ray distance of each centre
    miss2 = np.einsum("nsi,nsi->ns", centres, centres)[:, None, :] - t_c**2
    half = np.sqrt(np.maximum(radius**2 - miss2, 0.0))
    hit = (miss2 < radius**2) & (t_c - half < length[..., None] - OCCLUSION_EPS) & (t_c + half > 0)
    if own is not None:
        s_idx = np.arange(centres.shape[1])
        hit &= own[:, None] != s_idx[None, :]  # (M, S) mask, broadcast over frames
    return hit.any(axis=-1)


def project_visible(obj: RigidObject, positions: np.ndarray, quats: np.ndarray, points_obj: np.ndarray,
                    camera: Camera, fingertips_obj: np.ndarray | None = None, fingertip_radius: float = 0.0,
                    own_sphere: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free pixels and visibility of object points.

    Args:
        positions: (N, 3) COM, world frame, m; quats: (N, 4) XYZW.
        points_obj: (M, 3) object frame, m, on the surface (keypoints or contact points).
        fingertips_obj: (S, 3) object-frame centres of occluding fingertip spheres, or None.
        own_sphere: (M,) index of the sphere each point belongs to (-1 none), for fingertip points.
    Returns:
        pixels (N, M, 2) at the camera's resolution (NaN where invisible), visible (N, M) bool.
    """
    world = object_to_world(np.asarray(points_obj, float), positions, quats)  # (N, M, 3)
    px = camera.project(world)
    vis = (world[..., 2] > 1e-6) & camera.in_image(px)
    vis &= ~_mesh_occluded(obj, positions, quats, world)
    if fingertips_obj is not None and fingertip_radius > 0:
        centres = object_to_world(np.asarray(fingertips_obj, float), positions, quats)
        vis &= ~_sphere_occluded(world, centres, fingertip_radius, own_sphere)
    return np.where(vis[..., None], px, np.nan), vis


def add_noise(pixels: np.ndarray, visible: np.ndarray, noise: AnnotationNoise, camera: Camera,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Annotator noise on (N, M, 2) pixels with (N, M) visibility -> noisy pixels (NaN where
    invisible) and the new visibility. All draws are made at full shape, so the random stream does not
    depend on which points happen to be visible."""
    shape = visible.shape
    gauss = rng.normal(0.0, 1.0, shape + (2,)) * noise.noise_px
    drop = rng.random(shape) < noise.drop_prob
    is_outlier = rng.random(shape) < noise.outlier_prob
    angle = rng.uniform(0, 2 * np.pi, shape)
    mag = rng.uniform(0.5, 1.0, shape) * noise.outlier_px
    out = pixels + gauss
    out = out + (is_outlier * mag)[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    vis = visible & ~drop & camera.in_image(np.nan_to_num(out, nan=-1.0))
    return np.where(vis[..., None], out, np.nan), vis


def perturb_poses(poses: np.ndarray, sigma_m: float, sigma_rad: float, rng: np.random.Generator) -> np.ndarray:
    """(N, 7) [p, q xyzw] with Gaussian position (σ m) and rotation-vector (σ rad) noise, the stand-in
    for DatasetForce's noisy PnP pose annotation; σ = 0 returns the poses unchanged."""
    dp = rng.normal(0.0, 1.0, (len(poses), 3)) * sigma_m
    dr = rng.normal(0.0, 1.0, (len(poses), 3)) * sigma_rad
    if sigma_m == 0 and sigma_rad == 0:
        return np.array(poses, float)
    q = (Rotation.from_rotvec(dr) * Rotation.from_quat(poses[:, 3:7])).as_quat()
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return np.hstack([poses[:, :3] + dp, q])
