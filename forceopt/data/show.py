"""``forceopt data show``: a contact sheet (PNG) and a GIF of one sequence's frames with its annotated
keypoints, the contact points under the annotated pose and, where ground truth exists, the force
arrows at the contact points (drawing helpers in :mod:`forceopt.viz`).

Frames are the dataset's images (224×224 for the synthetic data); a sequence whose images are
missing is drawn on grey frames of ``ShowConfig.blank_size``, so annotations can still be inspected.
3D points are projected with ``camera.scaled(W, H)`` (the distorted model; the synthetic renders are
undistorted pinhole images, so near the image border drawn points can sit a pixel or two off).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from forceopt.data.datasetforce_read import DatasetForce
from forceopt.data.fileio import atomic_write_bytes
from forceopt.data.sequence import Sequence
from forceopt.errors import ForceoptError
from forceopt.viz import (
    auto_force_scale,
    blank_frame,
    contact_sheet_png,
    crop_frame,
    draw_legend,
    draw_overlay,
    gif_bytes,
    overlay_bounds,
    overlays_for_sequence,
    zoom_box,
)


@dataclass(frozen=True)
class ShowConfig:
    """Attributes:
    force_scale: arrow length per newton, m/N; None: the clip's longest arrow spans
        :data:`forceopt.viz.ARROW_FRACTION` of the object's pixel box (:func:`forceopt.viz.auto_force_scale`).
    zoom: crop every frame to the square around all drawn points of the clip (plus a margin).
    size: side of the drawn frames, px (crisper marks than on the 224 px source frames).
    blank_size: (W, H) of the grey frames used when images are missing.
    cols: columns of the contact sheet.
    max_frames: a longer sequence is drawn on this many evenly spaced frames, first and last included
        (the sheet and the GIF say so), and only those images are read: all 1,500 frames of a long clip
        took 5.7 GB and made an 1100×66040 px sheet.
    """

    force_scale: float | None = None
    zoom: bool = True
    size: int = 448
    blank_size: tuple[int, int] = (224, 224)
    cols: int = 5
    max_frames: int = 60

    def __post_init__(self):
        if self.force_scale is not None and not (self.force_scale > 0 and np.isfinite(self.force_scale)):
            raise ForceoptError(f"force_scale: must be a positive number, got {self.force_scale}")
        if self.size < 16 or self.cols < 1:
            raise ForceoptError(f"size must be >= 16 and cols >= 1, got {self.size}, {self.cols}")
        if not isinstance(self.max_frames, int) or self.max_frames < 2:
            raise ForceoptError(f"max_frames: must be a whole number >= 2, got {self.max_frames!r}")


@dataclass(frozen=True)
class ShowResult:
    sheet: Path
    gif: Path
    frames_found: int   # how many of the drawn frames' images existed
    frames_drawn: tuple[int, ...] = ()  # which frames of the sequence were drawn


def drawn_frames(n: int, max_frames: int) -> list[int]:
    """Every frame of a short sequence; ``max_frames`` evenly spaced ones, first and last included, of a
    long one."""
    if n <= max_frames:
        return list(range(n))
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, max_frames)})


def load_frames(ds: DatasetForce, seq: Sequence, blank_size: tuple[int, int],
                which: list[int] | None = None) -> tuple[list[np.ndarray], int]:
    """(H, W, 3) uint8 RGB frames of ``seq`` (grey where an image is missing; ``which``: only those
    frames) and how many were found."""
    frames, found = [], 0
    for adr in (seq.frames if which is None else [seq.frames[i] for i in which]):
        path = ds.frame_path(adr)
        try:
            with Image.open(path) as im:
                frames.append(np.asarray(im.convert("RGB")))
            found += 1
        except (FileNotFoundError, UnidentifiedImageError, OSError):
            frames.append(None)
    size = next(((f.shape[1], f.shape[0]) for f in frames if f is not None), blank_size)
    return [blank_frame(*size) if f is None or (f.shape[1], f.shape[0]) != size else f for f in frames], found


@dataclass(frozen=True)
class ClipMedia:
    """What a sequence offers a drawing beyond its annotations.

    Attributes:
        images: the clip's video frames T × (H, W, 3) uint8 RGB, or None when the dataset has none.
        true_forces: (T-1, 5, 3) ground-truth world-frame forces, N, or None.
        true_contacts: (5, 3) object-frame contact points of the ground truth, m, or None.
    """

    images: list[np.ndarray] | None = None
    true_forces: np.ndarray | None = None
    true_contacts: np.ndarray | None = None


def clip_media(ds: DatasetForce, seq: Sequence) -> ClipMedia:
    """The frames (None when not one image exists) and the ground truth (when the data has it) of
    ``seq``: one path for the single fit and the batch."""
    frames, found = load_frames(ds, seq, (224, 224))
    return ClipMedia(images=frames if found else None, true_forces=seq.gt_forces,
                     true_contacts=None if seq.gt_forces is None else seq.contacts)


def show_sequence(ds: DatasetForce, sequence_id: str, out_dir: str | Path, cfg: ShowConfig = ShowConfig()
                  ) -> ShowResult:
    """Write ``<out_dir>/<id>_sheet.png`` and ``<out_dir>/<id>.gif`` for one sequence."""
    seq = ds.load(sequence_id)
    which = drawn_frames(seq.n_frames, cfg.max_frames)
    frames, found = load_frames(ds, seq, cfg.blank_size, which)
    size = (frames[0].shape[1], frames[0].shape[0])
    poses = seq.poses if seq.poses is not None else seq.state0[None, :7].repeat(seq.n_frames, 0)
    scale = cfg.force_scale
    if scale is None:
        arrows = [] if seq.gt_forces is None else [(seq.gt_forces, seq.contacts)]
        scale = auto_force_scale(seq.keypoints_px, poses, seq.camera, size, arrows)
    # the data's forces are ground truth: drawn in the truth style (dashed) the fit GIFs use
    overlays = overlays_for_sequence(seq.keypoints_px, poses, seq.contacts, seq.camera, size,
                                     force_scale=scale, true_forces=seq.gt_forces)
    overlays = [overlays[i] for i in which]
    box = zoom_box(overlay_bounds(overlays), size) if cfg.zoom else (0, 0, size[0], size[1])
    truth = seq.gt_forces is not None
    drawn = [draw_legend(draw_overlay(*crop_frame(f, o, box, cfg.size)), truth) for f, o in zip(frames, overlays)]
    out = Path(out_dir)
    sheet, gif = out / f"{sequence_id}_sheet.png", out / f"{sequence_id}.gif"
    forces = "ground-truth forces" if seq.gt_forces is not None else "no ground-truth forces"
    part = "" if len(which) == seq.n_frames else f", {len(which)} of {seq.n_frames} frames evenly spaced"
    title = f"{sequence_id} ({seq.object.name}, {seq.split}, {forces}, {scale:.3g} m/N{part})"
    atomic_write_bytes(sheet, contact_sheet_png(drawn, [f"t={i}" for i in which], cfg.cols, title))
    # a third of real time (10 frames last 1 s); a thinned clip keeps its real duration's third
    step = (seq.n_frames - 1) / max(len(which) - 1, 1)
    atomic_write_bytes(gif, gif_bytes(drawn, seq.fps / 3 / step))
    return ShowResult(sheet, gif, found, tuple(which))
