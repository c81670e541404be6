"""The frozen-feature cache: every frame's backbone features computed once, on disk, fp16.

Layout: ``<cache>/features/<key>/<frame digest>.npy`` with ``key`` = sha256 of (backbone name,
weights digest, preprocessing); a frame digest is the sha256 of the image file's bytes, so a changed
frame gets new features and identical frames are shared (clips overlap at stride 1: frames, not clips,
are cached). One file per frame makes the cache resumable (a rerun computes only the missing files)
and atomic (each file is written to a temporary name and renamed); files are read memory-mapped, and an
entry verifies itself when read (a float16 array of the backbone's shape, finite): a truncated or foreign
file is recomputed, not trusted.
``<cache>`` defaults to ``$FORCEOPT_CACHE`` (``~/.cache/forceopt``).
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from forceopt.data.default import cache_dir
from forceopt.data.fileio import atomic_write_bytes
from forceopt.errors import ForceoptError
from learn.backbone import Backbone
from learn.data import load_frame


def frame_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:24]


class FeatureCache:
    """Features of one backbone + preprocessing.

    Args:
        backbone: the frozen Backbone; image_size: input side, px; root: cache directory.
    """

    def __init__(self, backbone: Backbone, image_size: int, root: str | Path | None = None):
        self.backbone = backbone
        self.image_size = int(image_size)
        ident = f"{backbone.config.name}|{backbone.digest}|{backbone.preprocessing(image_size)}"
        self.key = hashlib.sha256(ident.encode()).hexdigest()[:16]
        self.dir = Path(root if root is not None else cache_dir()) / "features" / self.key
        self.identity = ident

    def _path(self, digest: str) -> Path:
        return self.dir / f"{digest}.npy"

    def expected_shape(self) -> tuple[int, int, int]:
        """(C, h, w) of one frame's features (one forward pass of a blank frame)."""
        x = torch.zeros(1, 3, self.image_size, self.image_size)
        return tuple(self.backbone.features(x).shape[1:])

    def _entry(self, digest: str, shape: tuple[int, int, int]) -> np.ndarray | None:
        """A cache entry that verifies itself (a readable float16 array of ``shape``, finite), or None: a
        truncated, foreign or corrupt file is recomputed rather than trusted."""
        path = self._path(digest)
        if not path.is_file():
            return None
        try:
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError, EOFError):
            return None
        if arr.dtype != np.float16 or tuple(arr.shape) != shape or not np.isfinite(arr).all():
            return None
        return arr

    def features(self, frame_paths: list[Path], batch_size: int = 16, progress: bool = True) -> torch.Tensor:
        """(N, C, h, w) float16 features of the frames, computing the missing or bad ones (resumable).

        The returned tensor is built from memory-mapped files (read-only views copied into one tensor). A
        cache folder that cannot be written is a one-line error naming it (and $FORCEOPT_CACHE)."""
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ForceoptError(f"feature cache {self.dir}: cannot create it ({e.strerror or e}); set "
                                "$FORCEOPT_CACHE to a writable folder") from None
        shape = self.expected_shape()
        digests = [frame_digest(p) for p in frame_paths]
        entries = {d: self._entry(d, shape) for d in set(digests)}
        todo = sorted({d: p for d, p in zip(digests, frame_paths) if entries[d] is None}.items())
        bar = tqdm(total=len(todo), desc=f"features {self.backbone.config.name}", unit="img",
                   disable=not progress or not todo, leave=False)
        for i in range(0, len(todo), batch_size):
            chunk = todo[i:i + batch_size]
            x = torch.stack([load_frame(p, self.image_size) for _, p in chunk])
            f = self.backbone.features(x).to(torch.float16).numpy()
            for (d, _), arr in zip(chunk, f):
                try:
                    _atomic_save(self._path(d), arr)
                except OSError as e:
                    raise ForceoptError(f"feature cache {self.dir}: cannot write it ({e.strerror or e}); set "
                                        "$FORCEOPT_CACHE to a writable folder") from None
                entries[d] = arr
            bar.update(len(chunk))
        bar.close()
        return torch.from_numpy(np.stack([entries[d] for d in digests]))


def _atomic_save(path: Path, arr: np.ndarray) -> None:
    """``np.save`` through forceopt's atomic file write (a feature is ~50 kB: buffering it is free)."""
    buf = io.BytesIO()
    np.save(buf, arr)
    atomic_write_bytes(path, buf.getvalue())


def batch_features(backbone: Backbone, table: torch.Tensor | None, batch, jitter: float = 0.0) -> torch.Tensor:
    """(B, T, C, h, w) features of a batch: rows of the cached ``table`` (N, C, h, w) by
    ``batch.frame_index``, in the table's dtype (float16: the model's frame embedding converts them chunk
    by chunk, :mod:`learn.pointwise`), or — without a cache (fine-tuning, jitter) — the backbone's float32
    features of the batch's frames after colour jitter. A batch with motion context
    (``batch.context_index``, cache only): (B, T + 2C, C, h, w), the clip's frames in the middle."""
    if table is not None:
        idx = batch.frame_index if batch.context_index is None else batch.context_index
        return table.index_select(0, idx.flatten()).reshape(*idx.shape, *table.shape[1:])
    from learn.data import color_jitter

    if batch.context_index is not None:
        raise ForceoptError("motion_context: context frames come from the feature cache, and there is none")

    frames = color_jitter(batch.frames, jitter)
    b, t = frames.shape[:2]
    f = backbone.features(frames.flatten(0, 1))
    return f.reshape(b, t, *f.shape[1:])
