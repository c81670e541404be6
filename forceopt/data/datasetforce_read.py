"""Read a DatasetForce dataset (the authors' layout, or one written by forceopt) into Recordings and
fixed-length Sequences.

File conventions are converted here, at the boundary (:mod:`forceopt.data.datasetforce_layout`):
mesh-origin positions -> COM, w-first -> xyzw rotations, mesh-coordinate contacts -> object frame.
Clips are cut by the rule documented in :mod:`forceopt.data.clips`. Unusable keypoints (label > 2, or
no entry) become invisible: NaN coordinates and ``visible = False``, never made-up coordinates. A
frame without a pose annotation gets a NaN pose row in its Recording, and no clip contains it.

Where things come from:
    * objects: ``objects`` passed in, else ``objects_root`` (default ``<root>/objects_16k`` when it
      exists) through ``forceopt.objects.catalogue.load_ycb_object``, else the catalogue's
      ``get_object(name)``;
    * camera, gravity and simulation settings (force frame): ``synthetic/config.json`` when present,
      else DatasetForce's (world-frame forces, :attr:`DatasetForce.sim_config`);
    * ground truth: ``synthetic/ground_truth.npz`` when present.
"""

from __future__ import annotations

import difflib
import functools
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from forceopt.conventions import N_CONTACTS, UNRECORDED_FORCE_FRAME
from forceopt.data import datasetforce_layout as lay
from forceopt.data.clips import ClipWindow, TimelineEntry, cut_clips, state0_from_poses
from forceopt.data.dataset_config import DatasetConfig
from forceopt.data.fileio import read_json, read_npz
from forceopt.data.recording import Recording
from forceopt.data.sequence import SPLITS, Sequence
from forceopt.data.timing import JITTER_TOLERANCE, RecordingTiming, check_rate, recording_timing
from forceopt.errors import ForceoptError
from forceopt.objects.rigid import N_KEYPOINTS, RigidObject
from forceopt.sim.base import SimConfig

STATE0_POSES = 4  # the initial velocity from 4 poses: exact under a linearly varying force (clips.py);
# measured on the demo data's true poses: median |v0 error| 0.0007 m/s vs 0.0034 from 3 poses


@functools.lru_cache(maxsize=2)
def open_dataset_cached(root: str, fps: int | None = None, strict: bool = False) -> DatasetForce:
    """One reader per process and dataset root: opening parses every annotation file (~0.5 s at the
    paper's scale), so workers that load many sequences (batch pseudo-labelling, the fit benchmark;
    loky/ray/dask reuse their processes) open it once. The reader is read-only after construction."""
    return DatasetForce(root, fps=fps, strict=strict)


class DatasetForce:
    """A DatasetForce dataset on disk.

    Args:
        root: dataset directory (holds ``annotations/``).
        clip_length: L, frames per sequence (the paper: 10).
        objects_root: directory laid out as ``<OBJECT>/google_16k/`` (DatasetForce's ``objects_16k``);
            default ``<root>/objects_16k`` when present.
        fps: which ``*_fps_{FPS}.json`` files to read; None: the only one present.
        objects: objects by name, overriding every other source (tests, custom objects).
        strict: refuse a dataset where a clip window spans two clip indices; by default such windows
            are dropped, as the authors' loader did, and counted in ``n_dropped_spanning`` (the CLI
            reports the count).
    All annotation JSON is parsed (and checked) here, and every recording's time stamps are checked
    against the frame rate (median interval within ±0.5 % of 1/fps); a clip whose own intervals are not
    evenly spaced (a dropped frame, a duplicate or uneven time stamp) is listed but refused by
    :meth:`load` (rules and tolerances: :mod:`forceopt.data.timing`). Objects and arrays are built on
    first use.
    """

    def __init__(self, root: str | Path, clip_length: int = 10, objects_root: str | Path | None = None,
                 *, fps: int | None = None, objects: Mapping[str, RigidObject] | None = None,
                 strict: bool = False):
        self.root = Path(root)
        if not (self.root / lay.ANNOTATIONS).is_dir():
            raise ForceoptError(f"dataset: {self.root} has no {lay.ANNOTATIONS}/ directory")
        self.clip_length = int(clip_length)
        self.strict = bool(strict)
        self.dropped_spanning: list[tuple[str, str, str]] = []  # (split, object, start time)
        default_objects = self.root / "objects_16k"
        self.objects_root = Path(objects_root) if objects_root is not None else (
            default_objects if default_objects.is_dir() else None)
        self._given_objects = dict(objects or {})
        self.splits: tuple[str, ...] = tuple(s for s in SPLITS if (self.root / lay.clip_index_file(s)).is_file())
        if not self.splits:
            raise ForceoptError(f"missing annotation file: {self.root / lay.clip_index_file('train')} "
                                f"(no {{train,val,test}}_time_to_clip_ind.json)")
        self.fps = self._find_fps(fps)
        cfg_path = self.root / lay.SYNTHETIC_CONFIG
        self.config = (DatasetConfig.from_dict(read_json(cfg_path, "dataset config"), where=str(cfg_path))
                       if cfg_path.is_file() else DatasetConfig())

        self._states = _object_map(self._json(lay.obj_state_file(self.fps)), self._file(lay.obj_state_file(self.fps)))
        self._keypoints = _object_map(self._json(lay.keypoint_file(self.fps)), self._file(lay.keypoint_file(self.fps)))
        ft = self.root / lay.fingertip_file(self.fps)
        self._fingertips = _object_map(read_json(ft), str(ft)) if ft.is_file() else None
        self._contacts = _object_map(self._json(lay.contact_point_file()), self._file(lay.contact_point_file()))
        gt = self.root / lay.GROUND_TRUTH
        self._gt = read_npz(gt, "ground-truth file") if gt.is_file() else {}

        # (split, object, clip_ind) -> (timestamps, image paths), chronological.
        self._rec_index: dict[tuple[str, str, int], tuple[tuple[str, ...], tuple[str, ...]]] = {}
        self._timing: dict[tuple[str, str, int], RecordingTiming] = {}
        self._clips: dict[str, ClipWindow] = {}
        for split in self.splits:
            self._index_split(split)
        self._objects: dict[str, RigidObject] = {}
        self._recordings: dict[tuple[str, str, int], Recording] = {}

    @property
    def sim_config(self) -> SimConfig:
        """The simulation settings of this dataset's motion, for whatever simulates it again (the fit,
        ``learn``): the ones its config records (synthetic data: the generator's, its force frame
        included), else the reader's frame rate, the dataset's gravity and
        :data:`~forceopt.conventions.UNRECORDED_FORCE_FRAME` ("world", as the authors' PhysicsEnv
        applies forces), without compat. Raises ForceoptError if the reader's fps does not divide
        the default simulation rate."""
        if self.config.sim is not None:
            return self.config.sim
        return SimConfig(fps=self.fps, gravity=self.config.gravity, force_frame=self.force_frame)

    @property
    def force_frame(self) -> str:
        """The frame this dataset's forces are held in: the one its config records, else
        :data:`~forceopt.conventions.UNRECORDED_FORCE_FRAME` (the authors' data records none)."""
        return UNRECORDED_FORCE_FRAME if self.config.sim is None else self.config.sim.force_frame

    @property
    def n_dropped_spanning(self) -> int:
        """Clip windows dropped because they span two clip indices (none with ``strict``)."""
        return len(self.dropped_spanning)

    # ------------------------------------------------------------------ public API
    def sequence_ids(self, split: str | None = None) -> list[str]:
        """Ids of the sequences (of one split, or all), in split, object, time order."""
        if split is not None and split not in self.splits:
            raise ForceoptError(f"split: {split!r} not in this dataset (has {', '.join(self.splits)})")
        return [k for k, w in self._clips.items() if split is None or w.split == split]

    def window(self, sequence_id: str) -> ClipWindow:
        """Where a sequence comes from (recording and start frame)."""
        if sequence_id not in self._clips:
            close = difflib.get_close_matches(sequence_id, list(self._clips), n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(close)}?" if close else "; `forceopt data list` shows the ids"
            raise ForceoptError(f"unknown sequence {sequence_id!r} in {self.root}{hint}")
        return self._clips[sequence_id]

    def load(self, sequence_id: str) -> Sequence:
        """The Sequence ``sequence_id`` (see :class:`~forceopt.data.sequence.Sequence` for shapes).

        state0 is the first frame's annotated pose with the velocities of the first four poses (:func:`~forceopt.data.clips.state0_from_poses`); ground truth, when the dataset has it,
        is the recording's ground truth over the clip's frames. ``meta["time_jitter"]`` is the largest
        relative deviation of the clip's frame intervals from its recording's median.

        Raises ForceoptError (one line, :meth:`time_stamp_problem`) for a clip whose time stamps are not
        evenly spaced: the simulator steps every frame by 1/fps.
        """
        problem = self.time_stamp_problem(sequence_id)
        if problem is not None:
            raise ForceoptError(problem)
        w = self.window(sequence_id)
        rec = self._recording(w.split, w.object_name, w.clip_ind)
        s, e = w.start, w.start + w.length
        return Sequence(
            id=sequence_id, object=self.object(w.object_name), camera=self.config.camera,
            gravity=np.asarray(self.config.gravity, float), fps=self.fps, frames=rec.image_paths[s:e],
            keypoints_px=rec.keypoints_px[s:e].copy(), visible=rec.visible[s:e].copy(),
            state0=state0_from_poses(rec.poses[s:min(s + STATE0_POSES, e)], self.fps), contacts=rec.contacts.copy(),
            split=w.split, timestamps=rec.timestamps[s:e], poses=rec.poses[s:e].copy(),
            gt_states=None if rec.gt_states is None else rec.gt_states[s:e].copy(),
            gt_forces=None if rec.gt_forces is None else rec.gt_forces[s:e - 1].copy(),
            fingertips_px=None if rec.fingertips_px is None else rec.fingertips_px[s:e].copy(),
            meta={"dataset_root": str(self.root), "clip_ind": w.clip_ind, "start_frame": w.start,
                  "time_jitter": self.time_jitter(sequence_id)},
            force_frame=self.force_frame,
        )

    # ------------------------------------------------------------------ time stamps (forceopt.data.timing)
    def time_stamp_problem(self, sequence_id: str) -> str | None:
        """Why the clip cannot be simulated as it was recorded, in one line, or None when its frames are
        evenly spaced (within ±UNEVEN_TOLERANCE of its recording's median interval): the recording, the
        frame index and time stamp of the first odd interval, the interval against the median, and an
        evenly spaced clip of the same recording to fit instead."""
        w = self.window(sequence_id)
        key = (w.split, w.object_name, w.clip_ind)
        timing = self._timing[key]
        odd = timing.odd_in(w.start, w.start + w.length)
        if not odd:
            return None
        o = odd[0]
        runs = timing.even_runs()
        alt = min((c for c in self._clips.values()
                   if (c.split, c.object_name, c.clip_ind) == key and not timing.odd_in(c.start, c.start + c.length)),
                  key=lambda c: abs(c.start - w.start), default=None)
        if alt is not None:
            a, b = next(r for r in runs if r[0] <= alt.start <= r[1])
            instead = f"fit an evenly spaced clip of this recording instead (frames {a}-{b}, e.g. {alt.id})"
        else:
            spans = ", ".join(f"{a}-{b}" for a, b in runs)
            instead = f"no {w.length}-frame clip of this recording is evenly spaced (runs: frames {spans})"
        more = f" (and {len(odd) - 1} more odd interval(s) in the clip)" if len(odd) > 1 else ""
        return (f"{self._file(lay.clip_index_file(w.split))}: sequence {sequence_id}: time stamps not evenly "
                f"spaced: frame {o.frame} of {w.object_name} clip {w.clip_ind} (frame {o.frame - w.start} of "
                f"the sequence), at {o.key}, comes {o.interval_s:.4g} s after the previous frame, "
                f"{o.ratio:.2f}x the median interval {timing.median_s:.4g} s: {o.kind}{more}; the simulator "
                f"steps every frame by 1/{self.fps} s, so the clip is refused: {instead}, or fix the time stamps")

    def context_frames(self, sequence_id: str, k: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The image addresses of up to ``k`` frames of the clip's recording just before it and just after
        it (in time order), evenly spaced with it: they stop at the recording's ends and at an odd
        interval (:mod:`forceopt.data.timing`)."""
        w = self.window(sequence_id)
        key = (w.split, w.object_name, w.clip_ind)
        timing, images = self._timing[key], self._rec_index[key][1]
        s, e = w.start, w.start + w.length
        a = max(s - k, 0)
        while a < s and timing.odd_in(a, s + 1):
            a += 1
        b = min(e + k, len(images))
        while b > e and timing.odd_in(e - 1, b):
            b -= 1
        return tuple(images[a:s]), tuple(images[e:b])

    def time_jitter(self, sequence_id: str) -> float:
        """The largest relative deviation of the clip's frame intervals from its recording's median."""
        w = self.window(sequence_id)
        return self._timing[(w.split, w.object_name, w.clip_ind)].jitter_in(w.start, w.start + w.length)

    def uneven_sequences(self) -> list[str]:
        """Ids of the clips :meth:`load` refuses for their time stamps, in :meth:`sequence_ids` order."""
        return [sid for sid, w in self._clips.items()
                if self._timing[(w.split, w.object_name, w.clip_ind)].odd_in(w.start, w.start + w.length)]

    def jittery_sequences(self) -> list[str]:
        """Ids of the evenly spaced clips whose intervals still deviate from their recording's median by
        more than JITTER_TOLERANCE (fitted as evenly spaced; the commands report them)."""
        uneven = set(self.uneven_sequences())
        return [sid for sid in self._clips if sid not in uneven and self.time_jitter(sid) > JITTER_TOLERANCE]

    def recordings(self, split: str | None = None) -> list[Recording]:
        """Every recording (of one split, or all) as a Recording, in split, object, clip order."""
        if split is not None and split not in self.splits:
            raise ForceoptError(f"split: {split!r} not in this dataset (has {', '.join(self.splits)})")
        return [self._recording(*k) for k in sorted(self._rec_index, key=lambda k: (SPLITS.index(k[0]), k[1:]))
                if split is None or k[0] == split]

    def object(self, name: str) -> RigidObject:
        """The object ``name`` (sources in the module docstring), cached per reader."""
        if name not in self._objects:
            self._objects[name] = self._load_object(name)
        return self._objects[name]

    def frame_path(self, image_adr: str) -> Path:
        """Absolute path of a frame's image: ``<root>/<image_adr>``; if absent, the same file name under
        ``<root>/images/<OBJECT>/`` (the authors' addresses carry a site prefix, e.g. ``LMJTFY/``)."""
        direct = self.root / image_adr
        if direct.is_file():
            return direct
        parts = Path(image_adr).parts
        for i in range(1, len(parts)):
            if (self.root / Path(*parts[i:])).is_file():
                return self.root / Path(*parts[i:])
        return direct

    # ------------------------------------------------------------------ parsing
    def _file(self, rel: Path) -> str:
        return str(self.root / rel)

    def _json(self, rel: Path):
        return read_json(self.root / rel)

    def _find_fps(self, fps: int | None) -> int:
        found = sorted(int(p.stem.rsplit("_", 1)[1]) for p in (self.root / lay.ANNOTATIONS).glob(
            "time_to_obj_state_fps_*.json") if p.stem.rsplit("_", 1)[1].isdigit())
        if fps is not None:
            if fps not in found:
                raise ForceoptError(f"fps: no {lay.obj_state_file(fps).name} in {self.root / lay.ANNOTATIONS} "
                                    f"(rates present: {', '.join(map(str, found)) or 'none'})")
            return int(fps)
        if not found:
            raise ForceoptError(f"missing annotation file: {self.root / lay.obj_state_file(30)} "
                                "(no time_to_obj_state_fps_*.json)")
        if len(found) > 1:
            raise ForceoptError(f"dataset {self.root}: annotation files for several frame rates {found}; "
                                "choose one with --fps")
        return found[0]

    def _index_split(self, split: str) -> None:
        cfile = self._file(lay.clip_index_file(split))
        clip_map = _object_map(self._json(lay.clip_index_file(split)), cfile)
        sfile = self._file(lay.start_states_file(split))
        starts = self._json(lay.start_states_file(split))
        if not isinstance(starts, dict) or not isinstance(starts.get("timestamps"), list):
            raise ForceoptError(f"{sfile}: expected {{\"timestamps\": [time, ...]}}")
        for obj in sorted(clip_map):
            timeline, images = [], {}
            for key, entry in clip_map[obj].items():
                if not isinstance(entry, dict) or "clip_ind" not in entry:
                    raise ForceoptError(f"{cfile}: {obj} at {key}: expected {{\"clip_ind\", \"image_adr\"}}")
                try:
                    clip = int(entry["clip_ind"])
                except (TypeError, ValueError):
                    raise ForceoptError(f"{cfile}: {obj} at {key}: clip_ind {entry['clip_ind']!r} is not an integer") from None
                timeline.append(TimelineEntry(lay.parse_time(key, cfile), key, clip))
                images[key] = str(entry.get("image_adr", ""))
            timeline.sort(key=lambda e: e.time)
            for clip in sorted({e.clip_ind for e in timeline}):
                entries = [e for e in timeline if e.clip_ind == clip]
                keys = tuple(e.key for e in entries)
                timing = recording_timing([e.time for e in entries], keys)
                check_rate(timing, self.fps, f"{cfile}: {obj} clip {clip}")
                self._timing[(split, obj, clip)] = timing
                self._rec_index[(split, obj, clip)] = (keys, tuple(images[k] for k in keys))
            dropped: list[str] = []
            for w in cut_clips(obj, split, timeline, starts["timestamps"], self.clip_length,
                               not self.strict, where=cfile, posed=self._states.get(obj, {}), dropped=dropped):
                if w.id in self._clips:
                    raise ForceoptError(f"{cfile}: sequence {w.id} also in split {self._clips[w.id].split}")
                self._clips[w.id] = w
            self.dropped_spanning += [(split, obj, k) for k in dropped]

    def _recording(self, split: str, obj_name: str, clip: int) -> Recording:
        key = (split, obj_name, clip)
        if key in self._recordings:
            return self._recordings[key]
        times, images = self._rec_index[key]
        obj = self.object(obj_name)
        sfile = self._file(lay.obj_state_file(self.fps))
        pos, rot = np.empty((len(times), 3)), np.empty((len(times), 4))
        unposed = np.zeros(len(times), dtype=bool)
        for i, t in enumerate(times):
            entry = self._states.get(obj_name, {}).get(t)
            if entry is None:  # no clip contains this frame (rule 3 of forceopt.data.clips)
                pos[i], rot[i], unposed[i] = 0.0, [1.0, 0.0, 0.0, 0.0], True
                continue
            pos[i] = _floats(entry.get("position"), 3, f"{sfile}: {obj_name} at {t}: position")
            rot[i] = _floats(entry.get("rotation"), 4, f"{sfile}: {obj_name} at {t}: rotation")
        kfile = self._file(lay.keypoint_file(self.fps))
        kp = [_points(self._keypoints.get(obj_name, {}).get(t), N_KEYPOINTS, f"{kfile}: {obj_name} at {t}")
              for t in times]
        for t, (px, _) in zip(times, kp):
            _check_near_image(px, self.config.camera, f"{kfile}: {obj_name} at {t}")
        fingertips = None
        # Fingertips are optional per recording: present when any of its frames has an entry.
        if self._fingertips is not None and any(t in self._fingertips.get(obj_name, {}) for t in times):
            ffile = self._file(lay.fingertip_file(self.fps))
            fingertips = np.stack([_points(self._fingertips[obj_name].get(t), N_CONTACTS,
                                           f"{ffile}: {obj_name} at {t}")[0] for t in times])
        cfile = self._file(lay.contact_point_file())
        entry = self._contacts.get(obj_name, {}).get(str(clip))
        if not isinstance(entry, dict) or "contact_point" not in entry:
            raise ForceoptError(f"{cfile}: no contact points for {obj_name} clip {clip}")
        contacts = _floats(entry["contact_point"], (N_CONTACTS, 3), f"{cfile}: {obj_name} clip {clip}")
        poses = lay.mesh_poses_to_com_poses(pos, rot, obj.com_in_mesh)
        poses[unposed] = np.nan
        rec = Recording(
            object_name=obj_name, clip_ind=clip, split=split, fps=self.fps, timestamps=times,
            image_paths=images, keypoints_px=np.stack([k[0] for k in kp]), visible=np.stack([k[1] for k in kp]),
            poses=poses, contacts=contacts - obj.com_in_mesh,
            gt_states=self._gt.get(lay.gt_key(obj_name, clip, "states")),
            gt_forces=self._gt.get(lay.gt_key(obj_name, clip, "forces")),
            fingertips_px=fingertips,
        )
        self._recordings[key] = rec
        return rec

    def _load_object(self, name: str) -> RigidObject:
        if name in self._given_objects:
            return self._given_objects[name]
        from forceopt.objects.catalogue import get_object
        from forceopt.objects.ycb import load_ycb_object

        if self.objects_root is not None and (self.objects_root / name).is_dir():
            # A forceopt-written object carries its mass in the URDF; the authors' objects do not
            # (load_ycb_object then takes the YCB mass of the name).
            return load_ycb_object(self.objects_root, name, mass=_urdf_mass(self.objects_root / name))
        try:
            return get_object(name)
        except ForceoptError as e:
            where = self.objects_root if self.objects_root is not None else self.root / "objects_16k"
            raise ForceoptError(f"unknown object {name!r} (in {self._file(lay.obj_state_file(self.fps))}): "
                                f"not in {where} nor in the catalogue ({e})") from None


def _urdf_mass(folder: Path) -> float | None:
    """kg from ``google_16k/textured.urdf``'s ``<inertial><mass value>``, or None when absent."""
    urdf = folder / "google_16k" / "textured.urdf"
    if not urdf.is_file():
        return None
    try:
        node = ET.parse(urdf).getroot().find(".//inertial/mass")
        return None if node is None or node.get("value") is None else float(node.get("value"))
    except (ET.ParseError, ValueError) as e:
        raise ForceoptError(f"malformed URDF {urdf}: {e}") from None


# ---------------------------------------------------------------------- JSON value checks
def _object_map(data, where: str) -> dict:
    """Check the top level {object: {...}} of an annotation file."""
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ForceoptError(f"{where}: expected {{object: {{...}}}} at the top level")
    return data


def _floats(value, shape, where: str) -> np.ndarray:
    try:
        if isinstance(value, str) or any(isinstance(v, (str, bool)) for v in np.ravel(np.asarray(value, object))):
            raise TypeError
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ForceoptError(f"{where}: expected numbers, got {value!r}") from None
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if arr.shape != shape:
        raise ForceoptError(f"{where}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ForceoptError(f"{where}: NaN or infinite coordinates")
    return arr


def _check_near_image(px: np.ndarray, camera, where: str) -> None:
    """Refuse a usable point more than one image size off the image (x outside [-W, 2W], y outside
    [-H, 2H]): no annotator clicks there, and a fit would chase it (a point 5,000 px out was accepted).
    Points just outside the frame, of an object partly out of view, stay."""
    w, h = camera.width, camera.height
    off = (np.abs(px[:, 0] - w / 2) > 1.5 * w) | (np.abs(px[:, 1] - h / 2) > 1.5 * h)
    bad = np.isfinite(px).all(axis=1) & off
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ForceoptError(f"{where}: point {k} at ({px[k, 0]:.6g}, {px[k, 1]:.6g}) px lies more than one "
                            f"image size outside the {w}x{h} image")


def _points(entry, count: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """({"0".."count-1": {"x", "y", "label"}} or None) -> pixels (count, 2) NaN where unusable, visible
    (count,) bool. Usable: label <= 2 and finite x, y (a usable label with NaN coordinates is an error)."""
    px = np.full((count, 2), np.nan)
    vis = np.zeros(count, dtype=bool)
    if entry is None:
        return px, vis
    valid = {str(i) for i in range(count)}
    if not isinstance(entry, dict) or not set(entry) <= valid:
        n = len(entry) if isinstance(entry, dict) else type(entry).__name__
        raise ForceoptError(f"{where}: expected at most {count} points keyed \"0\"..\"{count - 1}\", got {n} "
                            f"(keys {sorted(entry) if isinstance(entry, dict) else '-'})")
    for k, point in entry.items():
        if not isinstance(point, dict) or "label" not in point:
            raise ForceoptError(f"{where}: point {k}: expected {{\"x\", \"y\", \"label\"}}")
        label = point["label"]
        if not isinstance(label, (int, float)) or isinstance(label, bool):
            raise ForceoptError(f"{where}: point {k}: label {label!r} is not a number")
        if label > lay.USABLE_MAX_LABEL:
            continue
        for c in ("x", "y"):
            v = point.get(c)
            if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool)):
                raise ForceoptError(f"{where}: point {k}: {c} {v!r} is not a number")
        xy = np.array([np.nan if point.get(c) is None else point[c] for c in ("x", "y")], dtype=float)
        if not np.isfinite(xy).all():
            raise ForceoptError(f"{where}: point {k} has label {label} but NaN coordinates {xy.tolist()}")
        px[int(k)], vis[int(k)] = xy, True
    return px, vis
