"""Drawing on video frames: keypoints, contact points, force arrows; contact sheets and GIFs.

Pixels here are in the *frame's* resolution (e.g. 224×224), not the annotation's 1920×1080:
:func:`rescale_px` converts annotations, and :func:`overlays_for_sequence` projects 3D points with
the frame camera (``camera.scaled(W, H)``). Frames are (H, W, 3) uint8 RGB. Finger colours follow the
paper's figures: thumb orange, index red, middle blue, ring green, pinky purple.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from forceopt.data.fileio import atomic_write_bytes
from forceopt.geometry.camera import Camera
from forceopt.geometry.projection import object_to_world, points_in_front

FINGER_COLOURS = ((255, 140, 0), (220, 20, 60), (30, 90, 255), (40, 170, 60), (150, 60, 200))
KEYPOINT_COLOUR = (255, 255, 0)        # annotated keypoints: yellow rings
PREDICTED_COLOUR = (0, 230, 230)       # simulated/predicted keypoints: cyan crosses
BLANK_GREY = 96


@dataclass(frozen=True)
class FrameOverlay:
    """What to draw on one frame, in frame pixels.

    Attributes:
        keypoints_px: (10, 2) annotated keypoints; NaN rows are not drawn.
        contacts_px: (5, 2) contact points, or None.
        force_tips_px: (5, 2) arrow tips (the contact point plus the scaled force), or None.
        predicted_px: (10, 2) predicted/simulated keypoints, or None.
        label: text drawn in the top-left corner.
    """

    keypoints_px: np.ndarray
    contacts_px: np.ndarray | None = None
    force_tips_px: np.ndarray | None = None
    predicted_px: np.ndarray | None = None
    label: str = ""


def rescale_px(px: np.ndarray, from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """(..., 2) pixels at ``from_size`` (W, H) to ``to_size`` (W, H) (NaN stays NaN)."""
    return np.asarray(px, float) * (np.array(to_size, float) / np.array(from_size, float))


def blank_frame(width: int, height: int) -> np.ndarray:
    """A grey (H, W, 3) uint8 frame, for sequences without images."""
    return np.full((height, width, 3), BLANK_GREY, dtype=np.uint8)


def draw_overlay(frame: np.ndarray, overlay: FrameOverlay, radius: float | None = None) -> np.ndarray:
    """A copy of ``frame`` (H, W, 3) uint8 with the overlay drawn on it; ``radius`` px (default ~1.5%
    of the frame width)."""
    img = Image.fromarray(np.ascontiguousarray(frame, dtype=np.uint8), "RGB")
    d = ImageDraw.Draw(img)
    r = radius if radius is not None else max(2.0, 0.015 * img.width)
    w = max(1, round(r / 2))
    if overlay.contacts_px is not None and overlay.force_tips_px is not None:
        for k, (a, b) in enumerate(zip(overlay.contacts_px, overlay.force_tips_px)):
            _arrow(d, a, b, FINGER_COLOURS[k % 5], w, 2.5 * r)
    for k, (x, y) in enumerate(_finite_rows(overlay.contacts_px)):
        d.ellipse([x - r, y - r, x + r, y + r], fill=FINGER_COLOURS[k % 5], outline=(0, 0, 0))
    for x, y in _finite_rows(overlay.keypoints_px):
        d.ellipse([x - r, y - r, x + r, y + r], outline=KEYPOINT_COLOUR, width=w)
    for x, y in _finite_rows(overlay.predicted_px):
        d.line([x - r, y - r, x + r, y + r], fill=PREDICTED_COLOUR, width=w)
        d.line([x - r, y + r, x + r, y - r], fill=PREDICTED_COLOUR, width=w)
    if overlay.label:
        d.text((3, 2), overlay.label, fill=(255, 255, 255))
    return np.asarray(img)


def overlays_for_sequence(keypoints_px: np.ndarray, poses: np.ndarray, contacts: np.ndarray,
                          annotation_camera: Camera, frame_size: tuple[int, int],
                          forces: np.ndarray | None = None, force_scale: float = 0.01,
                          predicted_px: np.ndarray | None = None) -> list[FrameOverlay]:
    """One overlay per frame of a clip.

    Args:
        keypoints_px: (T, 10, 2) annotations at the annotation camera's resolution (NaN = invisible).
        poses: (T, 7) [p COM, q xyzw] world frame, to place the contact points.
        contacts: (5, 3) object frame, m.
        annotation_camera: the 1920×1080 camera; frames use ``annotation_camera.scaled(*frame_size)``.
        frame_size: (W, H) of the frames.
        forces: (T-1, 5, 3) world-frame N, force t drawn on frame t (the transition it drives), or None.
        force_scale: arrow length per newton, m/N (in the world, then projected).
        predicted_px: (T, 10, 2) at the annotation resolution, or None.
    """
    cam = annotation_camera.scaled(*frame_size)
    full = (annotation_camera.width, annotation_camera.height)
    world = object_to_world(np.asarray(contacts, float), poses[:, :3], poses[:, 3:7])  # (T, 5, 3)
    contacts_px = _project(cam, world)
    out = []
    for t in range(len(poses)):
        tips = None
        if forces is not None and t < len(forces):
            tips = _project(cam, world[t] + force_scale * np.asarray(forces[t], float))
        out.append(FrameOverlay(
            keypoints_px=rescale_px(keypoints_px[t], full, frame_size),
            contacts_px=contacts_px[t], force_tips_px=tips,
            predicted_px=None if predicted_px is None else rescale_px(predicted_px[t], full, frame_size),
            label=f"{t}"))
    return out


def overlay_bounds(overlays: list[FrameOverlay]) -> tuple[float, float, float, float] | None:
    """(x0, y0, x1, y1) frame-pixel box holding every finite point of the overlays, or None."""
    pts = [np.asarray(a, float).reshape(-1, 2) for o in overlays
           for a in (o.keypoints_px, o.contacts_px, o.force_tips_px, o.predicted_px) if a is not None]
    pts = np.concatenate(pts) if pts else np.zeros((0, 2))
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return None
    return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())


def zoom_box(bounds: tuple[float, float, float, float] | None, frame_size: tuple[int, int],
             margin: float = 0.4, min_side: float = 24.0) -> tuple[int, int, int, int]:
    """A square integer crop box (x0, y0, x1, y1) around ``bounds`` with ``margin`` (fraction of the
    side) on each side, at least ``min_side`` px, clipped to the frame; the whole frame for None."""
    W, H = frame_size
    if bounds is None:
        return 0, 0, W, H
    cx, cy = (bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2
    side = min(max(bounds[2] - bounds[0], bounds[3] - bounds[1], min_side) * (1 + 2 * margin), W, H)
    x0 = int(np.clip(round(cx - side / 2), 0, W - side))
    y0 = int(np.clip(round(cy - side / 2), 0, H - side))
    return x0, y0, x0 + int(side), y0 + int(side)


def crop_frame(frame: np.ndarray, overlay: FrameOverlay, box: tuple[int, int, int, int], out_side: int
               ) -> tuple[np.ndarray, FrameOverlay]:
    """Crop ``frame`` to ``box`` and resize it to out_side × out_side (bilinear), moving the overlay's
    points along."""
    x0, y0, x1, y1 = box
    img = Image.fromarray(np.ascontiguousarray(frame[y0:y1, x0:x1])).resize((out_side, out_side), Image.BILINEAR)
    sx, sy = out_side / (x1 - x0), out_side / (y1 - y0)

    def move(a):
        return None if a is None else (np.asarray(a, float) - [x0, y0]) * [sx, sy]

    moved = FrameOverlay(move(overlay.keypoints_px), move(overlay.contacts_px), move(overlay.force_tips_px),
                         move(overlay.predicted_px), overlay.label)
    return np.asarray(img), moved


def contact_sheet_png(frames: list[np.ndarray], titles: list[str] | None = None, cols: int = 5,
                      title: str = "") -> bytes:
    """A grid of frames as PNG bytes (matplotlib, Agg backend, no timestamp metadata)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(frames)
    cols = max(1, min(cols, n))
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.2 * rows + (0.4 if title else 0)), squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i < n:
            ax.imshow(frames[i])
            if titles:
                ax.set_title(titles[i], fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def gif_bytes(frames: list[np.ndarray], fps: float) -> bytes:
    """An endlessly looping GIF of (H, W, 3) uint8 frames at ``fps``."""
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)


def write_png(path, png: bytes) -> None:
    atomic_write_bytes(path, png)


def write_gif(path, frames: list[np.ndarray], fps: float) -> None:
    """Write :func:`gif_bytes` atomically to ``path``."""
    atomic_write_bytes(path, gif_bytes(frames, fps))


def _project(cam: Camera, world: np.ndarray) -> np.ndarray:
    """(..., 2) pixels of world points (..., 3); NaN behind the camera (not drawn)."""
    px = np.asarray(cam.project(world), float)
    px[~points_in_front(world)] = np.nan
    return px


def _finite_rows(px):
    if px is None:
        return []
    return [tuple(map(float, row)) for row in np.asarray(px, float) if np.isfinite(row).all()]


def _arrow(d: ImageDraw.ImageDraw, a, b, colour, width: int, head: float) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return
    d.line([tuple(a), tuple(b)], fill=colour, width=width)
    v = b - a
    n = np.linalg.norm(v)
    if n < 1e-9:
        return
    u, perp = v / n, np.array([-v[1], v[0]]) / n
    h = min(head, 0.5 * n)
    d.polygon([tuple(b), tuple(b - h * u + 0.5 * h * perp), tuple(b - h * u - 0.5 * h * perp)], fill=colour)
