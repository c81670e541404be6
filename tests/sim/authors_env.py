"""The authors' environment (touchTorch's PhysicsEnv) rebuilt from its facts with raw pybullet calls,
nothing of forceopt.sim, and the 40 cases that measure how closely compat mode reproduces it.

Their env loads each object's ``textured.urdf`` (a link whose inertial origin is the COM in mesh
coordinates, its collision mesh an OBJ), overrides the mass to 0.02 kg with ``changeDynamics`` (so Bullet
recomputes the inertia from the collision shape), leaves damping at Bullet's default, sets gravity to their
float32 constant and steps at 240 Hz; per frame the state is read back into float32, every contact
snapped to its nearest collision vertex (fingers > 1 m away dropped), turned into a float32 world point
R_f32(q)·v + x, and the force ×4 applied there in the world frame on the first substep only; then 8 steps.

Run ``python -m tests.sim.authors_env`` for the count of the 40 cases (8 stand-ins at the authors' mesh
scale, 0.2 or 0.1 for the soup can, × 5 seeds) whose states match within 1e-6, per backend and per
``CompatConfig.collision_shape``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

G32 = np.array([-0.1397, 0.8652, -0.4816], dtype=np.float32)
AUTHORS_SCALE = {"standin_005_tomato_soup_can": 0.1}  # every other object 0.2 (DESIGN §6)
MATCH_ATOL = 1e-6


def write_urdf_body(obj, folder) -> Path:
    """``obj`` as their files hold it: the convex collision mesh as an OBJ in mesh coordinates (17
    significant digits; Bullet reads it in float32) and a URDF whose ``<inertial><origin>`` is the COM
    (``obj.com_in_mesh``), as forceopt's DatasetForce writer does. Returns the URDF's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    hull = obj.mesh.convex_hull
    verts = np.asarray(hull.vertices, float) + np.asarray(obj.com_in_mesh, float)
    lines = ["v {!r} {!r} {!r}".format(*map(float, v)) for v in verts]
    lines += ["f {} {} {}".format(*(int(i) + 1 for i in f)) for f in hull.faces]
    (folder / "collision.obj").write_text("\n".join(lines) + "\n")
    c = [float(x) for x in obj.com_in_mesh]
    urdf = folder / "textured.urdf"
    urdf.write_text(
        f'<?xml version="1.0"?>\n<robot name="{obj.name}">\n  <link name="base">\n'
        f'    <inertial>\n      <origin xyz="{c[0]!r} {c[1]!r} {c[2]!r}" rpy="0 0 0"/>\n'
        f'      <mass value="{float(obj.mass)!r}"/>\n'
        '      <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>\n    </inertial>\n'
        '    <collision>\n      <geometry><mesh filename="collision.obj"/></geometry>\n    </collision>\n'
        '  </link>\n</robot>\n')
    return urdf


def bullet_urdf_inertia(urdf, mass: float) -> np.ndarray:
    """(3,) the inertia diagonal ``getDynamicsInfo`` reports after ``loadURDF(urdf)`` and
    ``changeDynamics(mass=mass)`` (what their env's mass override gives)."""
    import pybullet

    cid = pybullet.connect(pybullet.DIRECT)
    try:
        uid = pybullet.loadURDF(str(urdf), physicsClientId=cid)
        pybullet.changeDynamics(uid, -1, mass=float(mass), physicsClientId=cid)
        return np.asarray(pybullet.getDynamicsInfo(uid, -1, physicsClientId=cid)[2])
    finally:
        pybullet.disconnect(cid)


def authors_rollout(obj, state0, forces, contacts, n_frames, folder=None, body="urdf"):
    """(T+1, 13) states and (3,) Bullet's inertia diagonal of the authors' env (module docstring).
    ``body``: "urdf" (theirs: ``loadURDF`` of :func:`write_urdf_body`'s files, in ``folder`` or a
    temporary one) or "hull" (``createMultiBody`` on a ``GEOM_MESH`` of the hull's vertices)."""
    import pybullet

    verts = np.asarray(obj.mesh.convex_hull.vertices, float)
    verts32 = verts.astype(np.float32)  # their torch copy of the vertices
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        if body == "urdf":
            with tempfile.TemporaryDirectory() as tmp:
                uid = pybullet.loadURDF(str(write_urdf_body(obj, folder or tmp)), physicsClientId=cid)
        else:
            col = pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=verts.tolist(), physicsClientId=cid)
            uid = pybullet.createMultiBody(baseMass=float(obj.mass), baseCollisionShapeIndex=col,
                                           physicsClientId=cid)
        pybullet.changeDynamics(uid, -1, mass=0.02, physicsClientId=cid)
        pybullet.setGravity(*(float(x) for x in G32), physicsClientId=cid)
        pybullet.setTimeStep(1 / 240.0, physicsClientId=cid)
        pybullet.resetBasePositionAndOrientation(uid, state0[0:3].tolist(), state0[3:7].tolist(), physicsClientId=cid)
        pybullet.resetBaseVelocity(uid, state0[7:10].tolist(), state0[10:13].tolist(), physicsClientId=cid)
        # snapping, in float32 as their torch code does
        d = np.linalg.norm(verts32[None] - contacts.astype(np.float32)[:, None], axis=-1)
        idx = d.argmin(1)
        keep = d[np.arange(len(idx)), idx] <= 1.0
        lever_obj = verts32[idx]
        rows = [state0]
        for t in range(n_frames):
            pos, quat = pybullet.getBasePositionAndOrientation(uid, physicsClientId=cid)
            x, y, z, w = np.asarray(quat, dtype=np.float32)
            one, two = np.float32(1), np.float32(2)
            r32 = np.array([[one - two * (y * y + z * z), two * (x * y - z * w), two * (x * z + y * w)],
                            [two * (x * y + z * w), one - two * (x * x + z * z), two * (y * z - x * w)],
                            [two * (x * z - y * w), two * (y * z + x * w), one - two * (x * x + y * y)]],
                           dtype=np.float32)
            world32 = lever_obj @ r32.T + np.asarray(pos, dtype=np.float32)
            for k in range(len(idx)):
                if keep[k]:
                    f = (forces[t, k].astype(np.float32) * np.float32(4.0)).astype(float)
                    pybullet.applyExternalForce(uid, -1, f.tolist(), world32[k].astype(float).tolist(),
                                                pybullet.WORLD_FRAME, physicsClientId=cid)
            for _ in range(8):
                pybullet.stepSimulation(physicsClientId=cid)
            pos, quat = pybullet.getBasePositionAndOrientation(uid, physicsClientId=cid)
            lin, ang = pybullet.getBaseVelocity(uid, physicsClientId=cid)
            rows.append(np.concatenate([pos, quat, lin, ang]))
        inertia = np.asarray(pybullet.getDynamicsInfo(uid, -1, physicsClientId=cid)[2])
        return np.stack(rows), inertia
    finally:
        pybullet.disconnect(cid)


def scaled(obj, scale: float):
    """``obj`` with its mesh scaled about the mesh origin (as their env's mesh scale does); same mass."""
    from forceopt.objects.rigid import RigidObject

    mesh = obj.mesh.copy()
    mesh.apply_translation(obj.com_in_mesh)
    mesh.apply_scale(scale)
    return RigidObject.from_mesh(f"{obj.name}_x{scale:g}", mesh, obj.mass,
                                 keypoints_mesh=(obj.keypoints + obj.com_in_mesh) * scale)


def case(obj, seed: int, n_frames: int = 20):
    """One case: a random state, small random forces, contacts near (not on) the surface and one
    masked finger at their -100 mask value."""
    from forceopt.sim.scenarios import random_state

    gen = np.random.default_rng(seed)
    s0 = random_state(gen, v_scale=0.05, w_scale=0.5)
    forces = 0.01 * gen.standard_normal((n_frames, 5, 3))
    verts = np.asarray(obj.mesh.vertices, float)
    contacts = verts[gen.choice(len(verts), 5)] + 0.003 * np.ptp(verts, 0).max() * gen.standard_normal((5, 3))
    contacts[4] = -100.0
    return s0, forces, contacts


def the_40_cases(seeds=range(5)):
    """(object, seed) for the 8 stand-ins at the authors' mesh scale × ``seeds``."""
    from forceopt.objects.catalogue import STANDIN_NAMES, get_object

    objs = [scaled(get_object(n), AUTHORS_SCALE.get(n, 0.2)) for n in STANDIN_NAMES]
    return [(o, s) for o in objs for s in seeds]


def state_difference(sim, obj, seed, compat, ref=None) -> float:
    """Largest state difference (quaternions up to sign) of ``sim`` in compat mode vs the authors' env."""
    from forceopt.sim import SimConfig
    from tests.common import quat_sign_aligned

    s0, forces, contacts = case(obj, seed)
    if ref is None:
        ref, _ = authors_rollout(obj, s0, forces, contacts, len(forces))
    out = sim.rollout_object(obj, s0, forces, contacts, SimConfig(compat=compat))
    return float(np.abs(quat_sign_aligned(out, ref) - ref).max())


def main() -> None:
    from forceopt.sim import CompatConfig, make_simulator

    cases = the_40_cases()
    refs = [authors_rollout(o, *case(o, s), 20)[0] for o, s in cases]
    for backend in ("pybullet", "torch", "casadi"):
        sim = make_simulator(backend)
        for shape in ("hull", "urdf"):
            d = np.array([state_difference(sim, o, s, CompatConfig(collision_shape=shape), r)
                          for (o, s), r in zip(cases, refs)])
            print(f"{backend:8s} collision_shape={shape}: {(d <= MATCH_ATOL).sum()} of {len(d)} within "
                  f"{MATCH_ATOL:g}; largest difference {d.max():.2e}, median {np.median(d):.2e}")


if __name__ == "__main__":
    main()
