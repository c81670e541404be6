"""Frames of the synthetic videos: PyBullet's TinyRenderer (CPU), 224×224 by default.

The view is the dataset camera itself (world frame = camera frame, OpenCV axes): the OpenGL view matrix
only flips y and z, and the projection matrix is the pinhole of ``camera.scaled(size, size)``. Renders are
**undistorted** (TinyRenderer has no lens model), so a keypoint's pixel in a frame is its *pinhole*
projection scaled to the frame; annotations at 1920×1080 are distorted (DatasetForce's camera) — the
two differ by up to a few pixels of the 224-px frame near its border.

The object is drawn part by part (one visual body per face colour of the mesh, faceted normals, so the
pose reads from the shading and the colours), the fingertips as small spheres at the contact points in
the paper's colours (thumb orange, index red, middle blue, ring green, pinky purple). Each
:class:`Renderer` owns its own DIRECT client, separate from the simulator's.
"""

from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils import bullet_client
from typing_extensions import Self

from forceopt.geometry.camera import Camera
from forceopt.objects.rigid import RigidObject

FINGERTIP_RGBA = (
    (1.0, 0.55, 0.0, 1.0),   # thumb: orange
    (0.9, 0.05, 0.05, 1.0),  # index: red
    (0.1, 0.25, 0.95, 1.0),  # middle: blue
    (0.1, 0.75, 0.2, 1.0),   # ring: green
    (0.6, 0.2, 0.8, 1.0),    # pinky: purple
)
DEFAULT_RGBA = (0.7, 0.7, 0.72, 1.0)
NEAR, FAR = 0.05, 5.0  # m, clipping planes
LIGHT_DIRECTION = (0.4, -1.0, -0.6)  # world frame, towards the light: above and behind the camera


def opengl_projection(camera: Camera, near: float = NEAR, far: float = FAR) -> list[float]:
    """Column-major 4×4 OpenGL projection of the pinhole (fx, fy, cx, cy) at the camera's resolution,
    for an eye looking down −z with y up (i.e. after :data:`VIEW_MATRIX`)."""
    w, h = camera.width, camera.height
    P = np.array([[2 * camera.fx / w, 0.0, 1.0 - 2 * camera.cx / w, 0.0],
                  [0.0, 2 * camera.fy / h, 2 * camera.cy / h - 1.0, 0.0],
                  [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
                  [0.0, 0.0, -1.0, 0.0]])
    return P.T.reshape(-1).tolist()


# OpenCV camera axes (x right, y down, z forward) -> OpenGL eye axes (x right, y up, z backward).
VIEW_MATRIX = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def _colour_groups(obj: RigidObject) -> list[tuple[tuple[float, ...], np.ndarray]]:
    """(rgba in [0, 1], face indices) per distinct face colour of the mesh (one grey group if none)."""
    mesh = obj.mesh
    colours = None
    if getattr(mesh.visual, "kind", None) == "face":
        colours = np.asarray(mesh.visual.face_colors, np.uint8)
    if colours is None:
        return [(DEFAULT_RGBA, np.arange(len(mesh.faces)))]
    uniq, inv = np.unique(colours, axis=0, return_inverse=True)
    return [(tuple(float(c) / 255.0 for c in uniq[i]), np.flatnonzero(inv.reshape(-1) == i))
            for i in range(len(uniq))]


def fingertip_centres(contacts: np.ndarray, inward_normals: np.ndarray, radius: float) -> np.ndarray:
    """(5, 3) object-frame centres of fingertip spheres of ``radius`` m resting on the surface at the
    contacts (5, 3) with inward normals (5, 3): the pad touches the object at the contact point."""
    return np.asarray(contacts, float) - radius * np.asarray(inward_normals, float)


class Renderer:
    """Renders one object with its five fingertips; reuse it for every frame of that object.

    Args:
        obj: the object (mesh in the object frame).
        camera: the dataset camera (full resolution); rendered at ``camera.scaled(size, size)``.
        size: output side, px.
        fingertip_radius: m.
    """

    def __init__(self, obj: RigidObject, camera: Camera, size: int = 224, fingertip_radius: float = 0.009):
        self.size = size
        self._client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._proj = opengl_projection(camera.scaled(size, size))
        self._parts = []
        mesh = obj.mesh
        for rgba, faces in _colour_groups(obj):
            # unshared vertices with face normals: faceted shading makes the orientation readable
            tri = mesh.triangles[faces].reshape(-1, 3)
            normals = np.repeat(mesh.face_normals[faces], 3, axis=0)
            vs = self._client.createVisualShape(pybullet.GEOM_MESH, vertices=tri.tolist(),
                                                indices=list(range(len(tri))), normals=normals.tolist(),
                                                rgbaColor=list(rgba))
            self._parts.append(self._client.createMultiBody(baseMass=0, baseVisualShapeIndex=vs))
        self._tips = []
        for rgba in FINGERTIP_RGBA:
            vs = self._client.createVisualShape(pybullet.GEOM_SPHERE, radius=fingertip_radius, rgbaColor=list(rgba))
            self._tips.append(self._client.createMultiBody(baseMass=0, baseVisualShapeIndex=vs))

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def render(self, position: np.ndarray, quat: np.ndarray, fingertips: np.ndarray | None) -> np.ndarray:
        """(size, size, 3) uint8 RGB of the object at (position (3,) COM m, quat (4,) XYZW), world frame,
        with fingertip spheres centred at ``fingertips`` (5, 3) object frame (None: no hand)."""
        c = self._client
        pos, q = [float(x) for x in position], [float(x) for x in quat]
        for uid in self._parts:
            c.resetBasePositionAndOrientation(uid, pos, q)
        if fingertips is not None:
            R = np.array(c.getMatrixFromQuaternion(q)).reshape(3, 3)
            world = np.asarray(fingertips) @ R.T + np.asarray(position)
            for uid, x in zip(self._tips, world):
                c.resetBasePositionAndOrientation(uid, x.tolist(), [0, 0, 0, 1])
        else:
            for uid in self._tips:
                c.resetBasePositionAndOrientation(uid, [0, 0, -10.0], [0, 0, 0, 1])  # behind the camera
        _, _, rgba, _, _ = c.getCameraImage(self.size, self.size, viewMatrix=VIEW_MATRIX,
                                            projectionMatrix=self._proj, renderer=pybullet.ER_TINY_RENDERER,
                                            lightDirection=list(LIGHT_DIRECTION), shadow=0)
        return np.asarray(rgba, np.uint8).reshape(self.size, self.size, 4)[..., :3].copy()

    def render_states(self, states: np.ndarray, fingertips: np.ndarray | None) -> np.ndarray:
        """(N, size, size, 3) uint8 frames for states (N, 13) (or poses (N, 7))."""
        return np.stack([self.render(s[0:3], s[3:7], fingertips) for s in states])
