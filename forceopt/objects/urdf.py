"""Export a RigidObject for PyBullet: an OBJ mesh and a URDF with its exact mass properties.

The URDF has one link whose inertial frame is the object frame (origin at the COM, zero rotation) and
states the mass and the full inertia tensor (ixx..izz, including the products of inertia). Load it with
``p.loadURDF(path, flags=p.URDF_USE_INERTIA_FROM_FILE)``; without that flag Bullet ignores the tensor
and guesses one from the collision shape's bounding box (DESIGN.md §4). The mesh is written in the
object frame, metres, for both visual and collision geometry.

Beware, for a tensor with products of inertia: Bullet diagonalises it and makes the principal-axes frame
the body's inertial frame, and the base pose PyBullet reads and writes (``getBasePositionAndOrientation``,
``resetBasePositionAndOrientation``) is that frame's. With ``q_in = getDynamicsInfo(body, -1)[4]``
the object-frame orientation is ``q_base ⊗ conj(q_in)``. Position is unaffected (origin at the COM).
"""

from __future__ import annotations

import re
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from forceopt.objects.rigid import RigidObject


def _safe_stem(name: str) -> str:
    """A file-name stem from an object name (keeps letters, digits, '-', '_')."""
    return re.sub(r"[^A-Za-z0-9_\-]+", "_", name) or "object"


def write_urdf(obj: RigidObject, directory: str | Path) -> Path:
    """Write ``<name>.obj`` and ``<name>.urdf`` into ``directory`` (created if needed).

    Returns:
        the URDF path. The OBJ is referenced by its file name, so keep the two together.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    stem = _safe_stem(obj.name)
    mesh_path = directory / f"{stem}.obj"
    obj.mesh.export(mesh_path, file_type="obj", include_color=False, include_texture=False)
    inertia_tensor = np.asarray(obj.inertia, dtype=float).tolist()  # python floats
    # repr() of a python float round-trips exactly, so PyBullet reads the doubles we hold
    entries = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}
    inertia = " ".join(f'{k}="{inertia_tensor[i][j]!r}"' for k, (i, j) in entries.items())
    mesh_ref = quoteattr(mesh_path.name)
    text = f"""<?xml version="1.0"?>
<robot name={quoteattr(obj.name)}>
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{float(obj.mass)!r}"/>
      <inertia {inertia}/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename={mesh_ref} scale="1 1 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename={mesh_ref} scale="1 1 1"/></geometry>
    </collision>
  </link>
</robot>
"""
    urdf_path = directory / f"{stem}.urdf"
    urdf_path.write_text(text)
    return urdf_path
