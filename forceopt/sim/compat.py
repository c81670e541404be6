"""The authors' environment (touchTorch's PhysicsEnv), convention by convention, for every backend.

What their env does, read from ``environments/physics_env.py`` and ``utils/environment_util.py`` of the
public touchTorch repository and measured with pybullet where it is Bullet's doing
(:class:`forceopt.sim.base.CompatConfig` switches each on or off):

- gravity is their raw float32 constant (the camera's direction, |g| = 1.0000128), damping Bullet's
  default 0.04f (both in :func:`forceopt.sim.params.resolve_dynamics`);
- the mass is overridden to 0.02 kg and Bullet recomputes the inertia of the collision shape for it:
  the box inertia of the shape's bounding box grown by collision margins — :func:`bullet_convex_inertia`.
  Their env loads the object's ``textured.urdf``, whose link shape is a btCompoundShape around the
  mesh's convex hull: its OBJ vertices are read in float32, the constant is 1/12, and
  ``L = (max − min) + 6·margin``, or ``+ 8·margin`` when the URDF's inertial origin is off the mesh
  origin (the COM, here: ``com_in_mesh ≠ 0``; any offset, even 1e-12 m; one margin more on each side,
  as a second compound around the first would add), measured with pybullet 3.2.7 to 2e-16. A body built from the vertices (``createMultiBody``, a btConvexHullShape)
  gets ``+ 6·margin`` with Bullet's 0.08333333 instead (``CompatConfig.collision_shape="hull"``);
- each contact point is snapped to the nearest vertex of the convex collision mesh, and a finger
  whose nearest vertex is further than 1 (m) gets no force — :func:`snap_contacts`;
- the world contact points are computed in float32 from the frame-start pose,
  ``fl32(R_f32(q) c_f32 + p_f32)``, and the float32 force acts there on the first substep (an
  impulse), so Bullet's lever arm is that point minus the (double) COM — :func:`float32_lever_arms`.

The convex collision mesh is the convex hull of the object's mesh (their release ships a
``*_convex.obj`` per object; ours is its hull, the same shape for a convex object).
"""

from __future__ import annotations

import numpy as np

from forceopt.errors import ForceoptError, check_choice
from forceopt.sim.base import COLLISION_SHAPES


def collision_vertices(obj) -> np.ndarray:
    """(V, 3) vertices of the convex collision mesh of ``obj``, object frame (origin COM), m."""
    return np.asarray(obj.mesh.convex_hull.vertices, float)


# Bullet's rounded 1/12 of btPolyhedralConvexShape::calculateLocalInertia (btCompoundShape uses 1/12.0)
_POLYHEDRAL_TWELFTH = 0.08333333


def bullet_convex_inertia(vertices: np.ndarray, mass: float, margin: float = 0.001, shape: str = "hull",
                          inertial_offset: bool = False) -> np.ndarray:
    """(3, 3) the (diagonal) inertia Bullet gives the convex hull of ``vertices`` (V, 3) with ``mass`` kg:
    the box of the bounding box's extents grown by collision margins (measured against pybullet).

    Args:
        shape: how the body was built. "hull": ``createMultiBody`` on a ``GEOM_MESH`` of the vertices
            (a btConvexHullShape): ``L = (max − min) + 6·margin``, Bullet's 0.08333333 for 1/12,
            double vertices. "urdf": ``loadURDF`` of a URDF whose collision mesh is an OBJ of the
            vertices, given here in the file's (mesh) coordinates: the OBJ loader reads them in
            float32, the link's shape is a btCompoundShape (1/12) and ``L = (max − min) + 6·margin``,
            or ``8·margin`` with ``inertial_offset`` (an ``<inertial><origin xyz>`` off the mesh
            origin, by any amount: one margin more on each side, as a second compound would add).
            An inertial origin with a rotation (rpy ≠ 0) is not modelled: this project writes none.
        inertial_offset: the URDF's inertial origin is not the mesh origin ("urdf" only).
    """
    v = np.asarray(vertices, float)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ForceoptError(f"vertices: expected shape (V, 3), got {v.shape}")
    check_choice("compat.collision_shape", shape, COLLISION_SHAPES)
    if shape == "hull":
        if inertial_offset:
            raise ForceoptError("inertial_offset: only a URDF (shape='urdf') has an inertial origin")
        lx, ly, lz = (v.max(0) - v.min(0)) + 6.0 * margin
        return float(mass) * _POLYHEDRAL_TWELFTH * np.diag([ly * ly + lz * lz, lx * lx + lz * lz,
                                                            lx * lx + ly * ly])
    v32 = v.astype(np.float32).astype(float)
    lx, ly, lz = (v32.max(0) - v32.min(0)) + (8.0 if inertial_offset else 6.0) * margin
    return float(mass) / 12.0 * np.diag([ly * ly + lz * lz, lx * lx + lz * lz, lx * lx + ly * ly])


def object_bullet_inertia(obj, mass: float, margin: float = 0.001, shape: str = "urdf") -> np.ndarray:
    """(3, 3) Bullet's inertia of ``obj``'s convex collision shape for ``mass`` kg, the body built as
    ``shape`` says (:func:`bullet_convex_inertia`). "urdf" is the authors' env: the object's URDF
    holds its mesh in mesh coordinates with the inertial origin at the COM (``com_in_mesh``), so the
    offset is there whenever ``com_in_mesh`` is not exactly 0 (Bullet tests the transform exactly)."""
    verts = collision_vertices(obj)
    if shape == "urdf":
        com = np.asarray(obj.com_in_mesh, float)
        return bullet_convex_inertia(verts + com, mass, margin, "urdf", inertial_offset=bool(np.any(com != 0)))
    return bullet_convex_inertia(verts, mass, margin, shape)


def snap_contacts(vertices: np.ndarray, contacts: np.ndarray, max_distance: float = 1.0):
    """Contacts (..., K, 3) moved to their nearest vertex of ``vertices`` (V, 3) (object frame), and
    (..., K) bool: the finger is within ``max_distance`` of it (else their env applies no force)."""
    c = np.asarray(contacts, float)
    v = np.asarray(vertices, float)
    d = np.linalg.norm(c[..., None, :] - v, axis=-1)  # (..., K, V)
    nearest = d.argmin(-1)
    active = np.take_along_axis(d, nearest[..., None], -1)[..., 0] <= max_distance
    return v[nearest], active


def _rotmat(q, xp):
    """Rotation matrices (..., 3, 3) of XYZW quaternions (..., 4), in the arithmetic of ``q``'s dtype."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    return xp.stack([xp.stack(r, -1) for r in rows], -2)


def float32_lever_arms(p: np.ndarray, q: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Object-frame contacts (..., K, 3) whose lever arm is the authors' float32 one at the pose
    p (..., 3), unit q (..., 4) XYZW: ``Rᵀ(fl32(R_f32 c_f32 + p_f32) − p)``, where R_f32 is computed in
    float32 from the float32 quaternion, as their torch env does (float64 result)."""
    p, q, c = (np.asarray(x, float) for x in (p, q, contacts))
    r32 = _rotmat(q.astype(np.float32), np)
    # c Rᵀ as a matmul (their torch.mm); float32 sums depend on the order, so match the common one
    world32 = np.matmul(c.astype(np.float32), np.swapaxes(r32, -1, -2)) + p.astype(np.float32)[..., None, :]
    r = _rotmat(q, np)
    return np.einsum("...ji,...kj->...ki", r, world32.astype(float) - p[..., None, :])


def float32_lever_arms_torch(p, q, contacts):
    """Torch flavour of :func:`float32_lever_arms` (p (B, 3), q (B, 4), contacts (B, K, 3)); the
    rounding is straight-through: the value is the float32 one, the derivative that of ``contacts``.
    The float32 arithmetic runs in numpy (a host copy per frame): float32 sums depend on their order,
    and numpy's matmul is the order the other backends (and the authors' env, rebuilt) use."""
    import torch

    with torch.no_grad():
        eff = float32_lever_arms(*(x.detach().cpu().double().numpy() for x in (p, q, contacts)))
        eff = torch.as_tensor(eff, dtype=contacts.dtype, device=contacts.device)
    return contacts + (eff - contacts.detach())


def prepare_contacts(bodies, forces, contacts):
    """The compat conventions that act on the inputs before integration, for every backend: float32
    forces, vertex snapping and its drop. ``forces`` (B, T, K, 3), ``contacts`` (B, K, 3) numpy or torch
    (matching); returns the same types. Snapping is not differentiable (contact gradients are zero,
    as in the authors' env, where the contact point only selected a vertex)."""
    compat = bodies.config.compat
    if compat is None or not (compat.snap_to_vertices or compat.float32):
        return forces, contacts
    import torch

    is_t = isinstance(contacts, torch.Tensor)
    if compat.snap_to_vertices:
        c_np = contacts.detach().cpu().double().numpy() if is_t else np.asarray(contacts, float)
        snapped, active = np.empty_like(c_np), np.empty(c_np.shape[:-1], bool)
        for obj in dict.fromkeys(bodies.objects):
            rows = [i for i, o in enumerate(bodies.objects) if o is obj]
            snapped[rows], active[rows] = snap_contacts(collision_vertices(obj), c_np[rows], compat.max_snap_distance)
        if is_t:
            contacts = torch.as_tensor(snapped, dtype=contacts.dtype, device=contacts.device)
            forces = forces * torch.as_tensor(active, dtype=forces.dtype, device=forces.device)[:, None, :, None]
        else:
            contacts = snapped
            forces = np.asarray(forces, float) * active[:, None, :, None]
    if compat.float32:
        if is_t:
            forces = forces + (forces.detach().float().to(forces.dtype) - forces.detach())
        else:
            with np.errstate(over="ignore"):  # an overflow is reported after the rollout
                forces = np.asarray(forces, float).astype(np.float32).astype(float)
    return forces, contacts
