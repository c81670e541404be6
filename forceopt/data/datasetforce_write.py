"""Write :class:`~forceopt.data.recording.Recording` values as a DatasetForce dataset.

The layout and file conventions are in :mod:`forceopt.data.datasetforce_layout`. Every file is
written atomically and byte-deterministically (same input -> same bytes; see
:mod:`forceopt.data.fileio`). Re-writing into an existing root replaces the files this writer owns
and leaves other files alone.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from PIL import Image
from trimesh.exchange.obj import export_obj

from forceopt.data import datasetforce_layout as lay
from forceopt.data.dataset_config import DatasetConfig
from forceopt.data.fileio import atomic_write_bytes, atomic_write_json, npz_bytes
from forceopt.data.recording import Recording
from forceopt.data.sequence import SPLITS
from forceopt.errors import ForceoptError
from forceopt.objects.rigid import RigidObject

JPEG_QUALITY = 95


def write_dataset(
    root: str | Path,
    recordings: list[Recording],
    objects: Mapping[str, RigidObject] | None = None,
    config: DatasetConfig | Mapping | None = None,
    images: Mapping[tuple[str, int], np.ndarray] | None = None,
    *,
    clip_length: int = 10,
    start_stride: int = 1,
) -> None:
    """Write a DatasetForce dataset under ``root``.

    Args:
        recordings: the videos; all at one fps; (object_name, clip_ind) unique; a recording's
            timestamps must not overlap another recording of the same object.
        objects: the objects by name. Needed for the mesh-frame conversion of poses and contact points
            (``com_in_mesh``), and written to ``objects_16k/<name>/google_16k/`` (``textured.obj``,
            ``textured.urdf`` with mass and inertia, ``<name>_keypoints.json``) so the dataset is
            self-contained. None: objects come from the catalogue (``get_object``) and are not written.
        config: camera, gravity, sim and generator settings (a :class:`DatasetConfig` or its dict form),
            written to ``synthetic/config.json``; None writes no config (readers assume DatasetForce's).
        images: frames per recording, keyed by (object_name, clip_ind), (N, H, W, 3) uint8, written as
            JPEG (quality 95) at the recording's ``image_paths``. None: the caller writes images itself.
        clip_length: L; the start states written are the frames i = 0, stride, 2·stride, ... of each
            recording with i + L <= N (so every start has a full clip within its recording).
        start_stride: spacing of the start states, frames.
    Ground truth (``gt_states``/``gt_forces``) of the recordings that have it goes to
    ``synthetic/ground_truth.npz``.
    """
    root = Path(root)
    recs = _checked(recordings, clip_length, start_stride)
    fps = recs[0].fps
    objs = _resolve_objects(recs, objects)
    cfg = _config(config)

    for split in SPLITS:
        clip_map: dict = {}
        starts: list[str] = []
        for r in (r for r in recs if r.split == split):
            obj_map = clip_map.setdefault(r.object_name, {})
            for t, img in zip(r.timestamps, r.image_paths):
                obj_map[t] = {"clip_ind": int(r.clip_ind), "image_adr": img}
            starts += [r.timestamps[i] for i in range(0, r.n_frames - clip_length + 1, start_stride)]
        atomic_write_json(root / lay.clip_index_file(split), clip_map)
        atomic_write_json(root / lay.start_states_file(split), {"timestamps": sorted(starts)})

    states: dict = {}
    keypoints: dict = {}
    fingertips: dict = {}
    contacts: dict = {}
    for r in recs:
        com = objs[r.object_name].com_in_mesh
        pos, rot = lay.com_poses_to_mesh_poses(np.asarray(r.poses, float), com)
        st = states.setdefault(r.object_name, {})
        kp = keypoints.setdefault(r.object_name, {})
        for i, t in enumerate(r.timestamps):
            st[t] = {"position": pos[i].tolist(), "rotation": rot[i].tolist()}
            kp[t] = _points_entry(r.keypoints_px[i], r.visible[i])
        if r.fingertips_px is not None:
            ft = fingertips.setdefault(r.object_name, {})
            for i, t in enumerate(r.timestamps):
                ft[t] = _points_entry(r.fingertips_px[i], np.isfinite(r.fingertips_px[i]).all(axis=1))
        contacts.setdefault(r.object_name, {})[str(r.clip_ind)] = {
            "contact_point": (np.asarray(r.contacts, float) + com).tolist()}
    atomic_write_json(root / lay.obj_state_file(fps), states)
    atomic_write_json(root / lay.keypoint_file(fps), keypoints)
    if fingertips:
        atomic_write_json(root / lay.fingertip_file(fps), fingertips)
    atomic_write_json(root / lay.contact_point_file(), contacts)

    if objects is not None:
        for name in sorted({r.object_name for r in recs}):
            write_object(root, objs[name])
    if cfg is not None:
        atomic_write_json(root / lay.SYNTHETIC_CONFIG, cfg.to_dict())
    gt = {}
    for r in recs:
        if r.gt_states is not None:
            gt[lay.gt_key(r.object_name, r.clip_ind, "states")] = np.asarray(r.gt_states, np.float64)
        if r.gt_forces is not None:
            gt[lay.gt_key(r.object_name, r.clip_ind, "forces")] = np.asarray(r.gt_forces, np.float64)
    if gt:
        atomic_write_bytes(root / lay.GROUND_TRUTH, npz_bytes(gt))
    if images:
        _write_images(root, recs, images)


def write_object(root: str | Path, obj: RigidObject) -> None:
    """Write ``obj`` as ``objects_16k/<name>/google_16k/`` in mesh coordinates (mesh = object frame
    shifted by ``com_in_mesh``): ``textured.obj``, ``textured.urdf`` (mass, inertia about the COM),
    ``<name>_keypoints.json`` ({"0".."9": [x, y, z]})."""
    d = Path(root) / lay.object_dir(obj.name)
    mesh = obj.mesh.copy()
    mesh.apply_translation(obj.com_in_mesh)
    # 17 fixed decimals keep sub-nanometre vertices; no header/colour so the bytes depend on geometry only.
    text = export_obj(mesh, include_normals=False, include_color=False, include_texture=False,
                      digits=17, header=None)
    atomic_write_bytes(d / "textured.obj", text.encode("utf-8"))
    kp = {str(i): (obj.keypoints[i] + obj.com_in_mesh).tolist() for i in range(len(obj.keypoints))}
    atomic_write_json(Path(root) / lay.object_keypoints_file(obj.name), kp)
    atomic_write_bytes(d / "textured.urdf", _urdf(obj).encode("utf-8"))


def _urdf(obj: RigidObject) -> str:
    c = [float(x) for x in obj.com_in_mesh]
    inn = [[float(x) for x in row] for row in obj.inertia]
    return (
        f'<?xml version="1.0"?>\n<robot name="{obj.name}">\n  <link name="base">\n'
        f'    <inertial>\n      <origin xyz="{c[0]!r} {c[1]!r} {c[2]!r}" rpy="0 0 0"/>\n'
        f'      <mass value="{float(obj.mass)!r}"/>\n'
        f'      <inertia ixx="{inn[0][0]!r}" ixy="{inn[0][1]!r}" ixz="{inn[0][2]!r}" '
        f'iyy="{inn[1][1]!r}" iyz="{inn[1][2]!r}" izz="{inn[2][2]!r}"/>\n    </inertial>\n'
        '    <visual>\n      <geometry><mesh filename="textured.obj"/></geometry>\n    </visual>\n'
        '    <collision>\n      <geometry><mesh filename="textured.obj"/></geometry>\n    </collision>\n'
        '  </link>\n</robot>\n'
    )


def _points_entry(px: np.ndarray, visible: np.ndarray) -> dict:
    """{"i": {"x", "y", "label"}} for (M, 2) pixels; an unusable point gets label 3 and keeps its
    coordinates if finite (null otherwise: JSON has no NaN)."""
    out = {}
    for i, (uv, vis) in enumerate(zip(np.asarray(px, float), visible)):
        x, y = (float(uv[0]), float(uv[1])) if np.isfinite(uv).all() else (None, None)
        out[str(i)] = {"x": x, "y": y, "label": lay.LABEL_VISIBLE if vis else lay.LABEL_INVISIBLE}
    return out


def _checked(recordings, clip_length: int, start_stride: int) -> list[Recording]:
    recs = list(recordings)
    if not recs:
        raise ForceoptError("write_dataset: recordings: empty list")
    if clip_length < 2 or start_stride < 1:
        raise ForceoptError(f"write_dataset: clip_length must be >= 2 and start_stride >= 1, "
                            f"got {clip_length}, {start_stride}")
    fps = {r.fps for r in recs}
    if len(fps) != 1:
        raise ForceoptError(f"write_dataset: recordings have several fps {sorted(fps)}; one file per fps")
    seen: dict[tuple[str, int], Recording] = {}
    times: dict[str, dict[str, int]] = {}
    for r in recs:
        if r.split not in SPLITS:
            raise ForceoptError(f"recording {r.object_name}/{r.clip_ind}: split must be one of {SPLITS}")
        key = (r.object_name, int(r.clip_ind))
        if key in seen:
            raise ForceoptError(f"write_dataset: recording {key[0]}/{key[1]} given twice")
        seen[key] = r
        owner = times.setdefault(r.object_name, {})
        for t in r.timestamps:
            lay.parse_time(t, f"recording {key[0]}/{key[1]} timestamps")
            if t in owner:
                raise ForceoptError(f"write_dataset: time {t} of {key[0]} is in clips {owner[t]} and {key[1]}")
            owner[t] = key[1]
    return recs


def _resolve_objects(recs, objects) -> dict[str, RigidObject]:
    names = sorted({r.object_name for r in recs})
    if objects is not None:
        missing = [n for n in names if n not in objects]
        if missing:
            raise ForceoptError(f"write_dataset: objects: no object for {missing}")
        return {n: objects[n] for n in names}
    from forceopt.objects.catalogue import get_object

    return {n: get_object(n) for n in names}


def _config(config) -> DatasetConfig | None:
    if config is None or isinstance(config, DatasetConfig):
        return config
    return DatasetConfig.from_dict(config, where="write_dataset: config")


def _write_images(root: Path, recs: list[Recording], images) -> None:
    by_key = {(r.object_name, int(r.clip_ind)): r for r in recs}
    for key in sorted(images):
        if key not in by_key:
            raise ForceoptError(f"write_dataset: images: no recording {key[0]}/{key[1]}")
        r, frames = by_key[key], np.asarray(images[key])
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[0] != r.n_frames or frames.shape[3] != 3:
            raise ForceoptError(f"write_dataset: images {key[0]}/{key[1]}: expected ({r.n_frames}, H, W, 3) "
                                f"uint8, got {frames.shape} {frames.dtype}")
        for rel, frame in zip(r.image_paths, frames):
            buf = io.BytesIO()
            Image.fromarray(frame, "RGB").save(buf, format="JPEG", quality=JPEG_QUALITY)
            atomic_write_bytes(root / rel, buf.getvalue())
