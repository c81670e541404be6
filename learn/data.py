"""Clips of a DatasetForce dataset as torch tensors: one typed sample per clip, one typed batch.

Shapes (B clips, T frames = clip_length, N = 10 keypoints, K = 5 contacts, O objects):
    frames:       (B, T, 3, H, W) float RGB in [0, 1] at ``image_size``, or None (features cached).
    frame_index:  (B, T) int64 rows of the split's frame table (``ClipDataset.frame_paths``).
    object_index: (B,) int64 rows of the :class:`ObjectTable`.
    keypoints_px: (B, T, N, 2) px at 1920×1080; **0 where invisible**, so no NaN reaches autograd.
    visible:      (B, T, N) bool.
    state0:       (B, 13) [p, q xyzw, v, ω] world (camera) frame, SI; contacts (B, K, 3) m object frame.
    contact_normals: (B, K, 3) unit inward mesh normals at the contacts, object frame.
    gt_forces:    (B, T-1, K, 3) N world (0 where ``has_gt`` is False); gt_states (B, T, 13).
    pseudo_forces:(B, T-1, K, 3) N world pseudo-labels joined by timestamps (0 where ``has_pseudo`` is False).
    poses:        (B, T, 7) annotated [p, q] per frame.
    context_index:(B, T + 2C) int64 frame-table rows of the clip with C = ``DataConfig.motion_context``
                  frames of its recording either side (a missing one: its nearest existing row), and
    context_reach:(B, 2) int64 how many of those exist [before, after]; both None when C = 0.
A time-reversed clip (``DataConfig.reverse``) plays the frames backwards, starts from the last annotated
pose with velocities estimated backwards, and has no ground-truth forces or pseudo-labels (gravity does
not reverse).
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from forceopt.data.clips import state0_from_poses
from forceopt.data.datasetforce_read import DatasetForce
from forceopt.data.default import resolve_data_root
from forceopt.data.pseudo_labels import read_pseudo_label_verdicts, read_pseudo_labels, verdicts_path
from forceopt.errors import ForceoptError
from forceopt.objects.surface import inward_normals
from learn.config import DataConfig


@dataclass(frozen=True, eq=False)
class ObjectTable:
    """The objects of a dataset, indexed by ``object_index`` (same order in every split).

    Attributes:
        names: O names; objects: the RigidObjects (the simulator needs them).
        mass (O,) kg; inertia (O, 3, 3) kg·m² body frame; keypoints (O, N, 3) m object frame;
        radius (O,) m, the largest distance of a mesh vertex from the COM;
        surface_points / surface_normals (O, S, 3) object frame, inward unit normals (S samples by area,
        seeded, for the soft surface assignment and the cone head).
    """

    names: tuple[str, ...]
    objects: tuple
    mass: torch.Tensor
    inertia: torch.Tensor
    keypoints: torch.Tensor
    radius: torch.Tensor
    surface_points: torch.Tensor
    surface_normals: torch.Tensor

    @classmethod
    def build(cls, objects, n_surface: int = 256, seed: int = 0) -> ObjectTable:
        import trimesh

        pts, nrm = [], []
        for o in objects:
            # trimesh's sampler takes a seed; inward normal = −face normal.
            p, face = trimesh.sample.sample_surface(o.mesh, n_surface, seed=seed)
            pts.append(np.asarray(p, float))
            nrm.append(-np.asarray(o.mesh.face_normals[face], float))
        f64 = torch.float64
        return cls(
            names=tuple(o.name for o in objects), objects=tuple(objects),
            mass=torch.tensor([o.mass for o in objects], dtype=f64),
            inertia=torch.tensor(np.stack([o.inertia for o in objects]), dtype=f64),
            keypoints=torch.tensor(np.stack([o.keypoints for o in objects]), dtype=f64),
            radius=torch.tensor([float(np.linalg.norm(o.mesh.vertices, axis=1).max()) for o in objects], dtype=f64),
            surface_points=torch.tensor(np.stack(pts), dtype=f64),
            surface_normals=torch.tensor(np.stack(nrm), dtype=f64))

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclass(frozen=True, eq=False)
class ClipBatch:
    """A batch of clips (module docstring for shapes); tensors float64 except frames/features (float32)."""

    ids: tuple[str, ...]
    object_index: torch.Tensor
    frame_index: torch.Tensor
    keypoints_px: torch.Tensor
    visible: torch.Tensor
    state0: torch.Tensor
    contacts: torch.Tensor
    contact_normals: torch.Tensor
    poses: torch.Tensor
    gt_forces: torch.Tensor
    gt_states: torch.Tensor
    has_gt: torch.Tensor
    pseudo_forces: torch.Tensor
    has_pseudo: torch.Tensor
    reversed: torch.Tensor
    frames: torch.Tensor | None = None
    features: torch.Tensor | None = None
    fingertip_contacts: torch.Tensor | None = None
    context_index: torch.Tensor | None = None
    context_reach: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def frame_start_states(self) -> torch.Tensor:
        """(B, T-1, 13) the state each transition's forces act from (regress, which does not simulate):
        frame 0's is ``state0``; a later frame's is its annotated pose with ``state0``'s velocities, or
        ``state0`` where the frame has no pose (its zeroed quaternion)."""
        later = torch.cat([self.poses[:, 1:-1], self.state0[:, None, 7:].expand(-1, self.poses.shape[1] - 2, -1)], -1)
        later = torch.where(self.poses[:, 1:-1, 3:7].norm(dim=-1, keepdim=True) > 0.5, later, self.state0[:, None])
        return torch.cat([self.state0[:, None], later], 1)

    def with_(self, **kw) -> ClipBatch:
        return replace(self, **kw)

    def to(self, device) -> ClipBatch:
        return replace(self, **{f.name: getattr(self, f.name).to(device) for f in fields(self)
                                if isinstance(getattr(self, f.name), torch.Tensor)})

    def select(self, rows) -> ClipBatch:
        """The sub-batch of ``rows`` (index tensor or list)."""
        rows = torch.as_tensor(rows, dtype=torch.long)
        kw = {f.name: getattr(self, f.name)[rows] for f in fields(self)
              if isinstance(getattr(self, f.name), torch.Tensor)}
        kw["ids"] = tuple(self.ids[i] for i in rows.tolist())
        return replace(self, **kw)


def collate(samples: list[dict]) -> ClipBatch:
    """Stack per-clip dicts made by :meth:`ClipDataset.__getitem__` into one ClipBatch."""
    out = {}
    for k in samples[0]:
        if k == "ids":
            out[k] = tuple(s[k] for s in samples)
        elif samples[0][k] is None:
            out[k] = None
        else:
            out[k] = torch.stack([s[k] for s in samples])
    return ClipBatch(**out)


def load_frame(path: Path, size: int) -> torch.Tensor:
    """(3, size, size) float RGB in [0, 1], PIL bilinear resize (the 16:9 aspect is squashed). A file PIL
    cannot decode (not an image, truncated) is a one-line ForceoptError naming it."""
    try:
        with Image.open(path) as im:
            im = im.convert("RGB")
            if im.size != (size, size):
                im = im.resize((size, size), Image.BILINEAR)
            arr = np.asarray(im, dtype=np.uint8).copy()
    except (OSError, ValueError, Image.DecompressionBombError) as e:  # UnidentifiedImageError is an OSError
        raise ForceoptError(f"frame {path}: not a readable image ({e.__class__.__name__}: "
                            f"{str(e).splitlines()[0] if str(e) else 'no detail'})") from None
    return torch.from_numpy(arr).permute(2, 0, 1).float() / 255.0


FINGERTIP_CONTACT_FRAMES = 3  # the frames the initial state is estimated from (forceopt.data.clips)


def _complete_grasp(contacts: np.ndarray, grasps: list, own: int | None) -> np.ndarray:
    """(K, 3) with NaN rows -> the unseen fingers from the grasp of ``grasps`` [(clip_ind, (K, 3))]
    nearest on the seen ones (mean distance), the recording ``own`` left out; unchanged without grasps."""
    others = [g for ind, g in grasps if ind != own]
    if not others:  # the object's only train recording is this clip's own
        return contacts
    pool = np.stack(others)
    seen = np.isfinite(contacts).all(-1)
    ref, cols = (contacts, seen) if seen.any() else (pool.mean(0), np.ones(len(seen), bool))
    nearest = pool[np.argmin(np.linalg.norm(pool[:, cols] - ref[cols], axis=-1).mean(-1))]
    return np.where(seen[:, None], contacts, nearest)


class ClipDataset(torch.utils.data.Dataset):
    """The clips of one split of a DatasetForce root.

    Args:
        root: dataset directory, or None for the embedded demo dataset.
        split: train | val | test.
        config: DataConfig (clip length, objects, reversal, image size).
        objects: ObjectTable to index into (share the train split's so indices agree), or None to build
            one over every object of the dataset.
        pseudo_labels: a pseudo-label file (``forceopt fit --split train`` writes one) or None.
        load_frames: read the images in ``__getitem__`` (False when features come from the cache).
        recordings: keep only clips of these (object, clip_ind) recordings (few-shot), or None.
    """

    def __init__(self, root, split: str, config: DataConfig = DataConfig(), objects: ObjectTable | None = None,
                 pseudo_labels: str | Path | None = None, load_frames: bool = True,
                 recordings: set[tuple[str, int]] | None = None):
        self.root = resolve_data_root(root)
        self.config = config
        self.reader = DatasetForce(self.root, clip_length=config.clip_length)
        if split not in self.reader.splits:
            raise ForceoptError(f"split: {split!r} not in {self.root} (has {', '.join(self.reader.splits)})")
        self.split = split
        ids = self.reader.sequence_ids(split)
        all_names = sorted({self.reader.window(i).object_name for s in self.reader.splits
                            for i in self.reader.sequence_ids(s)})
        if config.objects:
            missing = sorted(set(config.objects) - set(all_names))
            if missing:
                raise ForceoptError(f"--objects: {', '.join(missing)} not in {self.root} (has {', '.join(all_names)})")
            ids = [i for i in ids if self.reader.window(i).object_name in config.objects]
        if recordings is not None:
            ids = [i for i in ids if (self.reader.window(i).object_name, self.reader.window(i).clip_ind) in recordings]
        uneven = set(self.reader.uneven_sequences())
        if uneven & set(ids):  # the simulator steps every frame by 1/fps: such clips cannot be trained on
            skipped = [i for i in ids if i in uneven]
            warnings.warn(f"split {split}: {len(skipped)} clip(s) skipped, their time stamps are not evenly "
                          f"spaced: {self.reader.time_stamp_problem(skipped[0])}", stacklevel=2)
            ids = [i for i in ids if i not in uneven]
        if not ids:
            raise ForceoptError(f"dataset {self.root}: no {config.clip_length}-frame clips in split {split}"
                                + (f" for objects {', '.join(config.objects)}" if config.objects else ""))
        self.objects = objects if objects is not None else ObjectTable.build(
            [self.reader.object(n) for n in all_names])
        self.sequences = [self.reader.load(i) for i in ids]
        self._normals: dict[int, torch.Tensor] = {}  # sequence -> contact normals, filled on first use
        self.pseudo = None
        if pseudo_labels is not None:
            path = Path(pseudo_labels)
            if not path.is_file():
                raise ForceoptError(f"--pseudo-labels: {path} does not exist; make it with "
                                    f"`forceopt fit --split train --data {self.root} --out DIR`")
            self.pseudo = read_pseudo_labels(path)
            if config.pseudo_verdicts:
                self.pseudo = _trusted(self.pseudo, path, config.pseudo_verdicts)
        # The frame table: every distinct image of the split, in first-use order.
        self.frame_paths: list[Path] = []
        index: dict[str, int] = {}

        def row_of(f: str) -> int:
            if f not in index:
                index[f] = len(self.frame_paths)
                self.frame_paths.append(self.reader.frame_path(f))
            return index[f]

        self._frame_rows = [[row_of(f) for f in s.frames] for s in self.sequences]
        # Context frames join the table after the clips' own, so its rows still run in time order within
        # a recording wherever the clips cover it (model.set_feature_stats relies on that).
        self._context: list[tuple[list[int], int, int]] = []
        k = config.motion_context
        if k:
            for sid, rows in zip(ids, self._frame_rows):
                before, after = (list(map(row_of, fs)) for fs in self.reader.context_frames(sid, k))
                b, a = len(before), len(after)
                # the missing ones repeat the nearest existing row (savgol_operators reads none of them)
                ext = [(before or rows)[0]] * (k - b) + before + rows + after + [(after or rows)[-1]] * (k - a)
                self._context.append((ext, b, a))
        missing = next((p for p in self.frame_paths if not p.is_file()), None)
        if missing is not None:
            raise ForceoptError(f"dataset {self.root}: frame image {missing} does not exist "
                                "(learn needs the video frames; regenerate the dataset with images)")
        self.load_frames = load_frames
        self._fingertip_contacts: dict | None = None  # item -> (K, 3), by fit_fingertip_contacts
        self.items = [(i, False) for i in range(len(self.sequences))]
        if config.reverse:
            self.items += [(i, True) for i in range(len(self.sequences))]

    def __len__(self) -> int:
        return len(self.items)

    def object_names(self) -> list[str]:
        """The object of every item, in item order."""
        return [self.sequences[i].object.name for i, _ in self.items]

    def recordings(self) -> list[tuple[str, int]]:
        """The distinct (object, clip_ind) recordings of this split, sorted."""
        return sorted({(s.object.name, int(s.meta["clip_ind"])) for s in self.sequences})

    def fingerprint(self) -> str:
        """sha256 over the clip ids, their annotations and the frame files' names and sizes."""
        h = hashlib.sha256()
        for s in self.sequences:
            h.update(s.id.encode())
            h.update(np.nan_to_num(s.keypoints_px).tobytes())
            h.update(s.state0.tobytes())
            h.update(s.contacts.tobytes())
        for p in self.frame_paths:
            h.update(f"{p.name}:{p.stat().st_size}".encode())
        return h.hexdigest()[:16]

    def keypoint_table(self) -> np.ndarray:
        """(n_frames, N, 3) per row of the frame table: the annotated keypoints (x, y px at 1920×1080; 0
        where invisible) and visibility (1/0) of that image."""
        return self._point_table(10, lambda s: (s.keypoints_px, s.visible))

    def fingertip_table(self) -> np.ndarray:
        """(n_frames, 5, 3) per row of the frame table: the annotated fingertips (x, y px at 1920×1080; 0
        where not visible) and visibility (1/0) of that image (thumb .. pinky)."""
        def tips(s):
            if s.fingertips_px is None:
                raise ForceoptError(f"fingertips: {s.id} of {self.root} has no fingertip annotations "
                                    "(annotations/time_to_fingertip_fps_*.json)")
            return np.nan_to_num(s.fingertips_px), np.isfinite(s.fingertips_px).all(-1)

        return self._point_table(5, tips)

    def _point_table(self, n: int, points) -> np.ndarray:
        """(n_frames, n, 3): ``points(sequence)`` -> (px (T, n, 2), visible (T, n)) per row of the frame
        table, x, y zeroed where not visible."""
        out = np.zeros((len(self.frame_paths), n, 3))
        for s, rows in zip(self.sequences, self._frame_rows):
            px, vis = points(s)
            out[rows, :, :2] = np.where(vis[..., None], px, 0.0)
            out[rows, :, 2] = vis
        return out

    def grasps(self) -> dict[str, list[tuple[int, np.ndarray]]]:
        """object name -> [(clip_ind, contacts (K, 3) m object frame)], one per recording."""
        out: dict[str, list] = {}
        seen = set()
        for s in self.sequences:
            key = (s.object.name, int(s.meta["clip_ind"]))
            if key not in seen:
                seen.add(key)
                out.setdefault(s.object.name, []).append((key[1], s.contacts))
        return out

    def fit_fingertip_contacts(self, frames: int = FINGERTIP_CONTACT_FRAMES, progress: bool = False,
                               cache: str | Path | None = None) -> None:
        """Fit every item's contacts to its annotated fingertips (:func:`forceopt.annotate.contacts.
        fingertips_px_to_contacts`, the paper's supplementary eq. 1) in its first ``frames`` frames under
        their annotated poses — the frames the initial state is estimated from, so no later pose enters;
        afterwards each item carries ``fingertip_contacts`` (K, 3) m object frame, NaN for a finger not
        seen there (until :meth:`complete_fingertip_contacts`). Fits are cached under ``cache`` (default
        ``$FORCEOPT_CACHE``), keyed by their inputs and the fitting code."""
        from tqdm import tqdm

        from forceopt.annotate.contacts import ContactFitConfig, fingertips_px_to_contacts

        camera = self.reader.config.camera
        fit_cfg = ContactFitConfig()
        cache = _FingertipCache(f"{camera!r}|{fit_cfg!r}", cache)
        out = {}
        for si, rev in tqdm(self.items, desc=f"contacts from fingertips ({self.split})", unit="clip",
                            disable=not progress, leave=False):
            s = self.sequences[si]
            if s.fingertips_px is None or s.poses is None:
                raise ForceoptError(f"contact_prior fingertips: {s.id} of {self.root} has no fingertip "
                                    "annotations or no poses")
            order = (np.arange(s.n_frames)[::-1] if rev else np.arange(s.n_frames))[:frames]
            tips, poses = s.fingertips_px[order], s.poses[order]
            key = cache.key(s.object, poses, tips)
            c = cache.get(key)
            if c is None:
                c = np.full((5, 3), np.nan)
                if np.isfinite(tips).all(-1).any() and np.isfinite(poses).all():
                    fit = fingertips_px_to_contacts(s.object, camera, poses, tips, fit_cfg)
                    c[fit.solved] = fit.contacts[fit.solved]
                cache.put(key, c)
                if cache.added >= 500:  # a killed fit keeps most of its work
                    cache.save()
            out[(si, rev)] = c
        cache.save()
        self._fingertip_contacts = out

    def complete_fingertip_contacts(self, grasps: dict) -> None:
        """Each fitted item's unseen fingers from ``grasps`` (:meth:`grasps` of the train split): that
        finger of the grasp of the same object nearest on the fingers seen (the grasp nearest to the mean
        grasp when none is): a whole grasp, on the surface, the thumb opposing. A recording never
        completes itself."""
        if self._fingertip_contacts is None:
            raise ForceoptError("complete_fingertip_contacts: fit_fingertip_contacts first")
        for (si, rev), c in self._fingertip_contacts.items():
            s = self.sequences[si]
            own = int(s.meta["clip_ind"]) if self.split == "train" else None
            self._fingertip_contacts[(si, rev)] = _complete_grasp(c, grasps.get(s.object.name, []), own)

    def _contact_normals(self, si: int) -> torch.Tensor:
        """(K, 3) sequence ``si``'s inward mesh normals at its contacts (computed once per sequence)."""
        if si not in self._normals:
            s = self.sequences[si]
            self._normals[si] = torch.tensor(inward_normals(s.object, s.contacts), dtype=torch.float64)
        return self._normals[si]

    def __getitem__(self, i: int) -> dict:
        si, rev = self.items[i]
        s = self.sequences[si]
        T = s.n_frames
        order = np.arange(T)[::-1].copy() if rev else np.arange(T)
        f64 = torch.float64
        kp = s.keypoints_px[order]
        vis = s.visible[order]
        poses = s.poses[order] if s.poses is not None else np.full((T, 7), np.nan)
        if rev:
            state0 = state0_from_poses(poses[:3], s.fps)
        else:
            state0 = s.state0.copy()
        if self.config.zero_initial_velocity:
            state0[7:] = 0.0
        has_gt = s.gt_forces is not None and not rev
        has_pseudo = False
        pseudo = np.zeros((T - 1, 5, 3))
        if self.pseudo is not None and not rev:
            lab = self.pseudo.get(tuple(s.timestamps))
            if lab is not None:
                pseudo, has_pseudo = lab, True
        rows = torch.tensor(np.asarray(self._frame_rows[si])[order], dtype=torch.long)
        context_index = context_reach = None
        if self._context:
            ext, b, a = self._context[si]
            context_index = torch.tensor(ext[::-1] if rev else ext, dtype=torch.long)
            context_reach = torch.tensor([a, b] if rev else [b, a], dtype=torch.long)
        frames = None
        if self.load_frames:
            frames = torch.stack([load_frame(self.frame_paths[r], self.config.image_size) for r in rows.tolist()])
        return dict(
            ids=s.id + ("-rev" if rev else ""),
            object_index=torch.tensor(self.objects.index(s.object.name)),
            frame_index=rows,
            keypoints_px=torch.tensor(np.where(vis[..., None], kp, 0.0), dtype=f64),
            visible=torch.tensor(vis),
            state0=torch.tensor(state0, dtype=f64),
            contacts=torch.tensor(s.contacts, dtype=f64),
            contact_normals=self._contact_normals(si),
            poses=torch.tensor(np.nan_to_num(poses), dtype=f64),
            gt_forces=torch.tensor(s.gt_forces if has_gt else np.zeros((T - 1, 5, 3)), dtype=f64),
            gt_states=torch.tensor(s.gt_states if has_gt else np.zeros((T, 13)), dtype=f64),
            has_gt=torch.tensor(has_gt),
            pseudo_forces=torch.tensor(pseudo, dtype=f64),
            has_pseudo=torch.tensor(has_pseudo),
            reversed=torch.tensor(rev),
            frames=frames,
            features=None,
            fingertip_contacts=None if self._fingertip_contacts is None else
            torch.tensor(self._fingertip_contacts[(si, rev)], dtype=f64),
            context_index=context_index,
            context_reach=context_reach,
        )


class _FingertipCache:
    """Fitted fingertip contacts by the digest of their inputs (object, poses, fingertip pixels, camera,
    solver settings, the fitting module's source), in one file per camera and settings under
    ``<root>/fingertip_contacts``: a fit costs ~0.05 s a clip, minutes a split, and every run of a sweep
    asks for the same ones."""

    def __init__(self, ident: str, root: str | Path | None = None):
        import forceopt.annotate.contacts as fitter
        from forceopt.data.default import cache_dir

        ident += "|" + hashlib.sha256(Path(fitter.__file__).read_bytes()).hexdigest()
        root = Path(root) if root is not None else cache_dir()
        self.path = root / "fingertip_contacts" / (hashlib.sha256(ident.encode()).hexdigest()[:16] + ".npz")
        self.entries: dict[str, np.ndarray] = {}
        try:
            with np.load(self.path, allow_pickle=False) as z:
                self.entries = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError):  # absent or unreadable: refit
            pass
        self.added = 0  # entries not yet saved
        self._mesh: dict[str, str] = {}

    def key(self, obj, poses: np.ndarray, tips: np.ndarray) -> str:
        if obj.name not in self._mesh:
            m = obj.mesh
            self._mesh[obj.name] = hashlib.sha256(np.ascontiguousarray(m.vertices, float).tobytes()
                                                  + np.ascontiguousarray(m.faces, np.int64).tobytes()).hexdigest()
        h = hashlib.sha256(self._mesh[obj.name].encode())
        for a in (poses, tips):
            h.update(np.ascontiguousarray(a, float).tobytes())
        return h.hexdigest()[:32]

    def get(self, key: str) -> np.ndarray | None:
        c = self.entries.get(key)
        return None if c is None or c.shape != (5, 3) else np.array(c, float)

    def put(self, key: str, c: np.ndarray) -> None:
        self.entries[key] = c
        self.added += 1

    def save(self) -> None:
        """Write the merged entries atomically; a cache folder that cannot be written is skipped (the fits
        stand, only the next run refits)."""
        if not self.added:
            return
        import io

        from forceopt.data.fileio import atomic_write_bytes

        try:  # another process may have added entries meanwhile: keep theirs too
            with np.load(self.path, allow_pickle=False) as z:
                merged = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError):
            merged = {}
        merged.update(self.entries)
        buf = io.BytesIO()
        np.savez(buf, **merged)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(self.path, buf.getvalue())
        except OSError as e:
            warnings.warn(f"fingertip-contact cache {self.path}: not written ({e.strerror or e})", stacklevel=2)
        self.added = 0


def color_jitter(frames: torch.Tensor, strength: float) -> torch.Tensor:
    """Per-frame colour jitter (hue, saturation, brightness ±strength, kornia; torch's global RNG).

    Args:
        frames: (B, T, 3, H, W) RGB in [0, 1]. Returns the same shape.
    """
    if strength <= 0:
        return frames
    import kornia.augmentation as K

    aug = K.ColorJitter(brightness=strength, saturation=strength, hue=strength, p=1.0, same_on_batch=False)
    b, t = frames.shape[:2]
    return aug(frames.reshape(b * t, *frames.shape[2:])).reshape(frames.shape)


def _trusted(labels: dict, path: Path, keep: tuple[str, ...]) -> dict:
    """The labels whose fit verdict is in ``keep`` (``forceopt fit``'s verdicts beside ``path``)."""
    verdicts = read_pseudo_label_verdicts(path)
    if verdicts is None:
        raise ForceoptError(f"--pseudo-verdicts: {path} has no verdicts beside it ({verdicts_path(path).name}); "
                            "it was not written by `forceopt fit --split`, so there is nothing to filter on")
    kept = {k: v for k, v in labels.items() if verdicts.get(k) in keep}
    if not kept:
        raise ForceoptError(f"--pseudo-verdicts {','.join(keep)}: none of the {len(labels)} pseudo-labels in "
                            f"{path} has that verdict")
    return kept
