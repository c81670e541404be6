"""A tiny DatasetForce dataset written BY HAND with plain json.dump in the authors' layout (w-first
rotations, mesh-origin positions, str(datetime) times, label-3 and missing keypoints) — not by the
forceopt writer, so the reader is checked against the format itself."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import trimesh

from forceopt.objects.rigid import RigidObject

OBJECT = "048_hammer"
COM_IN_MESH = np.array([0.03, -0.02, 0.05])
N_FRAMES = 12
CLIP = 7
T0 = dt.datetime(2019, 5, 1, 10, 0, 0)  # str() of this one has no ".000000": the reader must cope
S = np.sqrt(0.5)


def hammer() -> RigidObject:
    """Stand-in object: a box whose COM is at COM_IN_MESH in mesh coordinates."""
    mesh = trimesh.creation.box(extents=[0.04, 0.06, 0.3])
    mesh.apply_translation(COM_IN_MESH)
    return RigidObject.from_mesh(OBJECT, mesh, 0.665)


def times() -> list[str]:
    return [str(T0 + dt.timedelta(microseconds=33333 * i)) for i in range(N_FRAMES)]


def mesh_position(i: int) -> list[float]:
    """Mesh-origin position of frame i: moving along x by 1 cm per frame."""
    return [0.1 + 0.01 * i, 0.2, 0.8]


# Every frame rotated 90° about the camera z axis, w first: (cos 45°, 0, 0, sin 45°).
ROTATION_WXYZ = [S, 0.0, 0.0, S]
# Rz(90°) maps (x, y, z) to (-y, x, z): the COM sits at mesh_position + (0.02, 0.03, 0.05).
COM_OFFSET_WORLD = np.array([0.02, 0.03, 0.05])
CONTACTS_MESH = [[0.05, 0.0, 0.1], [0.01, 0.03, 0.1], [0.01, 0.03, 0.12], [0.01, 0.03, 0.14], [0.01, 0.03, 0.16]]


def keypoints(i: int) -> dict:
    kp = {str(k): {"x": 100.0 * k + i, "y": 50.0 + k, "label": k % 3} for k in range(10)}
    if i == 2:
        kp["3"]["label"] = 3          # unusable
    if i == 4:
        del kp["5"]                    # missing
    return kp


def write(root: Path, extra_clip: bool = False) -> None:
    """Write the fixture under root. ``extra_clip`` adds clip 8 right after clip 7 in the same split
    right after it in the same split, so the start at frame 3 (9 frames left in clip 7) spans both."""
    ann = root / "annotations"
    ann.mkdir(parents=True)
    ts = times()
    clip_map = {OBJECT: {t: {"clip_ind": CLIP, "image_adr": f"LMJTFY/images/{OBJECT}/image_{i}.jpeg"}
                         for i, t in enumerate(ts)}}
    states = {OBJECT: {t: {"position": mesh_position(i), "rotation": ROTATION_WXYZ} for i, t in enumerate(ts)}}
    kps = {OBJECT: {t: keypoints(i) for i, t in enumerate(ts) if i != 6}}  # frame 6: no entry at all
    contacts = {OBJECT: {str(CLIP): {"contact_point": CONTACTS_MESH}}}
    # Starts: frame 0, frame 2, frame 3 (only 9 frames left: dropped), a time of no clip (dropped).
    starts = [ts[0], ts[2], ts[3], str(T0 - dt.timedelta(days=1))]
    if extra_clip:
        more = [str(T0 + dt.timedelta(microseconds=33333 * (N_FRAMES + i))) for i in range(N_FRAMES)]
        for i, t in enumerate(more):
            clip_map[OBJECT][t] = {"clip_ind": CLIP + 1, "image_adr": f"images/{OBJECT}/x_{i}.jpeg"}
            states[OBJECT][t] = {"position": mesh_position(i), "rotation": ROTATION_WXYZ}
        contacts[OBJECT][str(CLIP + 1)] = {"contact_point": CONTACTS_MESH}
    for name, data in [
        ("train_time_to_clip_ind.json", clip_map),
        ("train_cleaned_start_states.json", {"timestamps": starts}),
        ("test_time_to_clip_ind.json", {}),
        ("test_cleaned_start_states.json", {"timestamps": []}),
        ("time_to_obj_state_fps_30.json", states),
        ("time_to_keypoint_fps_30.json", kps),
        ("clean_clip_to_contact_point.json", contacts),
    ]:
        with open(ann / name, "w") as f:
            json.dump(data, f)
    img = root / "images" / OBJECT
    img.mkdir(parents=True)
    (img / "image_0.jpeg").write_bytes(b"not really a jpeg")
