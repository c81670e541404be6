"""``forceopt poses`` and ``forceopt contacts``: the paper's annotation tools (supplementary).

poses:    per-frame PnP poses of one sequence (``--sequence``) or every sequence of a split
          (``--split``); writes ``<out>/<sequence>.json`` (per-frame pose, reprojection RMS, errors) and
          ``<out>/<sequence>.npz`` (the same arrays). Errors are against the true states when the data
          has them (synthetic), else against the dataset's own pose annotation.
contacts: contact points on the mesh from the fingertip pixel annotations of the *recording* the
          sequence belongs to (the dataset keeps one set of contact points per recording; ``--frames
          sequence`` restricts the fit to the sequence's own frames), under the dataset's annotated
          poses, PnP poses or (synthetic data) the true poses; writes ``<out>/<sequence>.json`` with
          the points, per-finger RMS and the error against the dataset's contact points.
With ``--json`` each command prints one JSON object per sequence on stdout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forceopt.cli.common import OUT_HELP, add_command, flag, out_dir
from forceopt.data.fileio import check_output_dir
from forceopt.conventions import N_CONTACTS
from forceopt.errors import ForceoptError

POSE_SOURCES = ("annotated", "pnp", "true")
FRAME_SETS = ("recording", "sequence")


@dataclass
class PosesFlags:
    sequence: str = flag("", "one sequence id (`forceopt data list` shows them)")
    split: str = flag("", "every sequence of this split instead", choices=("train", "val", "test"))
    data: str = flag("", "DatasetForce dataset root (default: the embedded demo data)")
    out: str = flag("", OUT_HELP.format("runs/poses; one <sequence>.json/.npz pair per sequence"))
    min_visible: int = flag(4, "frames with fewer visible keypoints are left unsolved")
    json: bool = flag(False, "print one JSON object per sequence on stdout")


@dataclass
class ContactsFlags:
    sequence: str = flag("", "sequence id; its recording's fingertip annotations are used")
    data: str = flag("", "DatasetForce dataset root (default: the embedded demo data)")
    out: str = flag("", OUT_HELP.format("runs/contacts; one <sequence>.json per sequence"))
    poses: str = flag("annotated", "poses under which the fingertips are seen", choices=POSE_SOURCES)
    frames: str = flag("recording", "fit over the whole recording or the sequence's frames only",
                       choices=FRAME_SETS)
    samples: int = flag(4000, "surface candidates for the global initialisation")
    json: bool = flag(False, "print one JSON object on stdout")


def _dataset(data: str):
    from forceopt.data.datasetforce import DatasetForce
    from forceopt.data.default import resolve_data_root

    return DatasetForce(resolve_data_root(data or None))


def _nan_to_none(a: np.ndarray) -> list:
    """Nested lists with NaN as null (JSON has no NaN)."""
    return [_nan_to_none(x) for x in a] if np.ndim(a) else (None if not np.isfinite(a) else float(a))


def _write_json(path: Path, value) -> None:
    from forceopt.data.fileio import atomic_write_json

    atomic_write_json(path, value)


def _pose_track(ds, sid: str, seq, cache: dict, min_visible: int):
    """PnP track of ``seq``: its recording's track (solved once per recording, kept in ``cache``) cut to
    the sequence's frames — the sliding windows of a split overlap, and frames are independent."""
    from forceopt.annotate.poses import keypoints_px_to_poses

    w = ds.window(sid)
    key = (w.split, w.object_name, w.clip_ind)
    if key not in cache:
        rec, _ = _recording_of(ds, sid)
        cache[key] = keypoints_px_to_poses(rec.keypoints_px, rec.visible, seq.object.keypoints, seq.camera,
                                           min_visible)
    return cache[key].frames(w.start, w.start + w.length)


def run_poses(f: PosesFlags) -> int:
    from forceopt.data.fileio import atomic_write_bytes, npz_bytes
    from forceopt.fit.batch_store import safe_name

    if bool(f.sequence) == bool(f.split):
        raise ForceoptError("poses: give exactly one of --sequence ID or --split S")
    out = check_output_dir(out_dir(f.out, "poses"))  # before any work
    ds = _dataset(f.data)
    ids = [f.sequence] if f.sequence else ds.sequence_ids(f.split)
    if not ids:
        raise ForceoptError(f"--split: no sequences in {f.split!r}")
    cache: dict = {}
    for sid in ids:
        seq = ds.load(sid)
        track = _pose_track(ds, sid, seq, cache, f.min_visible)
        reference = None
        if seq.gt_states is not None:
            track, reference = track.with_ground_truth(seq.gt_states[:, :7]), "ground_truth"
        elif seq.poses is not None:
            track, reference = track.with_ground_truth(seq.poses), "dataset_poses"
        errors = reference is not None
        frames = [{
            "timestamp": seq.timestamps[t] if seq.timestamps else str(t),
            "position": _nan_to_none(track.poses[t, :3]), "quaternion_xyzw": _nan_to_none(track.poses[t, 3:]),
            "rms_px": _nan_to_none(track.rms_px[t]), "n_visible": int(track.n_visible[t]),
            "solved": bool(track.solved[t]),
            **({"rotation_error": _nan_to_none(track.rotation_error[t]),
                "translation_error_m": _nan_to_none(track.translation_error_m[t])} if errors else {}),
        } for t in range(seq.n_frames)]
        summary = {"sequence": sid, "error_reference": reference, **track.summary()}
        name = safe_name(sid)
        _write_json(out / f"{name}.json", {"summary": summary, "frames": frames})
        arrays = {"poses": track.poses, "rms_px": track.rms_px, "n_visible": track.n_visible,
                  "solved": track.solved}
        if errors:
            arrays |= {"rotation_error": track.rotation_error, "translation_error_m": track.translation_error_m}
        atomic_write_bytes(out / f"{name}.npz", npz_bytes(arrays))
        if f.json:
            print(json.dumps({**summary, "files": [str(out / f"{name}.json"), str(out / f"{name}.npz")]}))
    if not f.json:
        print(f"poses of {len(ids)} sequence(s) written to {out}")
    return 0


def _recording_of(ds, sid: str):
    w = ds.window(sid)
    for rec in ds.recordings(w.split):
        if rec.object_name == w.object_name and rec.clip_ind == w.clip_ind:
            return rec, w
    raise ForceoptError(f"sequence {sid}: its recording {w.object_name}/{w.clip_ind} is missing")


def _poses_of(source: str, ds, rec, obj, sl: slice) -> np.ndarray:
    """(T, 7) poses of the recording's frames ``sl`` from the chosen source."""
    if source == "annotated":
        return rec.poses[sl]
    if source == "true":
        if rec.gt_states is None:
            raise ForceoptError("--poses true: this dataset has no ground truth (synthetic data only)")
        return rec.gt_states[sl, :7]
    from forceopt.annotate.poses import keypoints_px_to_poses

    return keypoints_px_to_poses(rec.keypoints_px[sl], rec.visible[sl], obj.keypoints, ds.config.camera).poses


def run_contacts(f: ContactsFlags) -> int:
    from forceopt.annotate.contacts import ContactFitConfig, fingertips_px_to_contacts
    from forceopt.fit.batch_store import safe_name

    if not f.sequence:
        raise ForceoptError("contacts: --sequence ID is required")
    out = check_output_dir(out_dir(f.out, "contacts"))  # before any work
    ds = _dataset(f.data)
    rec, w = _recording_of(ds, f.sequence)
    if rec.fingertips_px is None:
        raise ForceoptError(f"sequence {f.sequence}: the dataset has no fingertip annotations for its recording")
    obj = ds.object(rec.object_name)
    sl = slice(w.start, w.start + w.length) if f.frames == "sequence" else slice(None)
    poses = _poses_of(f.poses, ds, rec, obj, sl)
    keep = np.isfinite(poses).all(1)  # frames without a pose (PnP unsolved) cannot be used
    if not keep.any():
        raise ForceoptError(f"sequence {f.sequence}: no frame has a pose (--poses {f.poses})")
    tips = rec.fingertips_px[sl][keep]
    fit = fingertips_px_to_contacts(obj, ds.config.camera, poses[keep], tips, ContactFitConfig(n_samples=f.samples))
    err = fit.errors_m(rec.contacts)
    result = {
        "sequence": f.sequence, "object": rec.object_name, "clip_ind": rec.clip_ind, "poses": f.poses,
        "frames": f.frames, "n_frames_used": len(tips),
        "contacts_m": _nan_to_none(fit.contacts), "rms_px": _nan_to_none(fit.rms_px),
        "n_annotated_frames": fit.n_frames.astype(int).tolist(),
        "error_m": _nan_to_none(err), "mean_error_m": _nan_to_none(np.nanmean(err) if fit.solved.any() else np.nan),
    }
    path = out / f"{safe_name(f.sequence)}.json"
    _write_json(path, result)
    if f.json:
        print(json.dumps({**result, "file": str(path)}))
    else:
        from forceopt.viz import FINGER_NAMES

        for k in range(N_CONTACTS):
            print(f"{FINGER_NAMES[k]:>6}: {fit.n_frames[k]:3d} frames, rms {fit.rms_px[k]:7.2f} px, "
                  f"error vs dataset {1e3 * err[k]:7.2f} mm")
        print(f"written to {path}")
    return 0


def register(subparsers) -> None:
    add_command(subparsers, "poses", PosesFlags, run_poses,
                "6D object poses from the 2D keypoint annotations, per frame (PnP)")
    add_command(subparsers, "contacts", ContactsFlags, run_contacts,
                "contact points on the mesh from 2D fingertip annotations across a recording")
