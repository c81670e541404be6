"""Synthetic grasps: five fingertip contacts on an object's graspable surface, thumb opposing the fingers.

A grasp is drawn in the object frame:
1. a graspable region (a handle when the object has one, with probability ``HANDLE_PROB``) and a thumb
   point on it, area-uniform;
2. the opposing point: a ray from the thumb through the part along its inward normal (tilted by up to
   ``MAX_TILT_DEG``) exits on the far side;
3. index..pinky in a row through the opposing point, ~``FINGER_SPACING`` apart, along the region's axis
   when it has one (fingers wrap around a handle) — each snapped to the closest surface point;
4. accepted only if all five lie inside the region, every finger's normal opposes the thumb's, the
   fingers are distinct, and the
   friction-cone SOCP can hold the object against gravity from each of the 6 axis directions
   (:func:`forceopt.wrench.distribute_wrench` feasible).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from forceopt.conventions import N_CONTACTS, G
from forceopt.errors import ForceoptError
from forceopt.objects.grasp import graspable_face_mask
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import closest_surface_points, sample_surface
from forceopt.wrench import distribute_wrench

FINGER_NAMES = ("thumb", "index", "middle", "ring", "pinky")
HANDLE_PROB = 0.8
MAX_TILT_DEG = 12.0
FINGER_SPACING = (0.017, 0.021)  # m, centre-to-centre of adjacent fingertips
MIN_SEPARATION = 0.008  # m, fingertips closer than this count as one
MAX_SNAP = 0.012  # m, a finger may move this far when snapped onto the surface
OPPOSITION_COS = -0.2  # n_finger · n_thumb must be below this


@dataclass(frozen=True)
class Grasp:
    """Five fingertip contacts (thumb, index, middle, ring, pinky).

    Attributes:
        contacts: (5, 3) object frame (origin at COM), m, on the surface.
        normals: (5, 3) unit inward surface normals there, object frame.
        region: index of the grasp region used (-1: whole surface).
    """

    contacts: np.ndarray
    normals: np.ndarray
    region: int = -1


def _region_choice(obj: RigidObject, rng: np.random.Generator) -> int:
    regions = tuple(getattr(obj, "grasp_regions", ()))
    if not regions:
        return -1
    handles = [i for i, r in enumerate(regions) if r.kind == "handle"]
    others = [i for i in range(len(regions)) if i not in handles]
    if handles and (not others or rng.random() < HANDLE_PROB):
        return int(handles[rng.integers(len(handles))])
    return int(others[rng.integers(len(others))])


def _exit_point(obj: RigidObject, start: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """First surface crossing of the ray start + s·direction, s > 1 mm (the far side of the part)."""
    locs, _, _ = obj.mesh.ray.intersects_location(start[None], direction[None], multiple_hits=True)
    if len(locs) == 0:
        return None
    s = (locs - start) @ direction
    ok = s > 1e-3
    if not ok.any():
        return None
    return locs[ok][np.argmin(s[ok])]


def _candidate(obj: RigidObject, rng: np.random.Generator) -> Grasp | None:
    region = _region_choice(obj, rng)
    mask = None
    axis = None
    if region >= 0:
        reg = obj.grasp_regions[region]
        mask = graspable_face_mask(obj.mesh, (reg,))
        axis = reg.axis
        if not mask.any():
            return None
    thumb = sample_surface(obj, 1, rng, face_mask=mask)
    p_t, n_t = thumb.points[0], thumb.normals[0]
    tilt = Rotation.from_rotvec(_random_perpendicular(n_t, rng) * np.deg2rad(MAX_TILT_DEG) * rng.random())
    p_o = _exit_point(obj, p_t, tilt.apply(n_t))
    if p_o is None:
        return None
    # The row of fingers runs along the region axis (projected onto the tangent plane) or a random tangent.
    n_o = closest_surface_points(obj, p_o).normals
    line = axis if axis is not None else _random_perpendicular(n_o, rng)
    line = line - (line @ n_o) * n_o
    if np.linalg.norm(line) < 1e-6:
        line = _random_perpendicular(n_o, rng)
    line /= np.linalg.norm(line)
    if rng.random() < 0.5:
        line = -line
    spacing = rng.uniform(*FINGER_SPACING)
    # the thumb opposes the gap between index and middle, give or take half a finger
    offsets = (np.arange(4) - 0.5 - rng.uniform(0.0, 1.0)) * spacing
    side = np.cross(n_o, line)
    bend = rng.normal(0.0, 0.003, 4)  # fingertips are not exactly in a row
    targets = p_o + offsets[:, None] * line + bend[:, None] * side
    fingers = closest_surface_points(obj, targets)
    if (np.linalg.norm(fingers.points - targets, axis=1) > MAX_SNAP).any():
        return None
    contacts = file_exact(np.vstack([p_t, fingers.points]), obj.com_in_mesh)
    # faces are selected by their centroid, but long faces (a handle's sides) reach beyond the region
    if region >= 0 and not obj.grasp_regions[region].contains(contacts).all():
        return None
    normals = np.vstack([n_t, fingers.normals])
    if (normals[1:] @ n_t > OPPOSITION_COS).any():
        return None
    d = np.linalg.norm(contacts[:, None] - contacts[None], axis=-1) + np.eye(N_CONTACTS)
    if d.min() < MIN_SEPARATION:
        return None
    return Grasp(contacts, normals, region)


def _random_perpendicular(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    v -= (v @ n) * n
    return v / np.linalg.norm(v)


def file_exact(points: np.ndarray, offset: np.ndarray, iterations: int = 4) -> np.ndarray:
    """``points`` moved by at most a few ulps so that ``(points + offset) - offset == points`` exactly.

    DatasetForce stores contact points in mesh coordinates (object frame + ``com_in_mesh``); without
    this, the float round trip moves them by ~1e-17 m, and a squeezing grasp is an unstable equilibrium
    that amplifies such a change to ~1e-8 over a 12-frame rollout. With it, a rollout from the files is
    bit-identical to the generator's."""
    p = np.asarray(points, float)
    for _ in range(iterations):
        back = (p + offset) - offset
        if np.array_equal(back, p):
            return p
        p = back
    return p


def holds_against_gravity(obj: RigidObject, grasp: Grasp, mu: float, min_normal: float) -> bool:
    """True if cone-respecting pushing forces can hold the object still with gravity along each of
    the 6 object-frame axis directions (static wrench ``[−m g; 0]``)."""
    dirs = np.vstack([np.eye(3), -np.eye(3)])
    w = np.hstack([-obj.mass * G * dirs, np.zeros((6, 3))])
    sol = distribute_wrench(w, np.broadcast_to(grasp.contacts, (6, N_CONTACTS, 3)),
                            np.broadcast_to(grasp.normals, (6, N_CONTACTS, 3)), mu=mu, min_normal=min_normal)
    return sol.feasible


def sample_grasp(obj: RigidObject, rng: np.random.Generator, mu: float = 0.8, min_normal: float = 0.0,
                 max_tries: int = 50) -> Grasp:
    """Draw a grasp (see the module docstring) with ``rng`` as the only source of randomness."""
    for _ in range(max_tries):
        g = _candidate(obj, rng)
        if g is not None and holds_against_gravity(obj, g, mu, min_normal):
            return g
    raise ForceoptError(f"{obj.name}: no valid grasp found in {max_tries} tries (mu={mu})")
