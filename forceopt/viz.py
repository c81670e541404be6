"""Drawing on video frames: keypoints, contact points, force arrows; contact sheets and GIFs.

Pixels here are in the *frame's* resolution (e.g. 224×224), not the annotation's 1920×1080:
:func:`rescale_px` converts annotations, and :func:`overlays_for_sequence` projects 3D points with
the frame camera (``camera.scaled(W, H)``). Frames are (H, W, 3) uint8 RGB. Finger colours follow the
paper's figures: thumb orange, index red, middle blue, ring green, pinky purple — one scheme
(:data:`FINGER_COLOURS`, :data:`FINGER_NAMES`) for the GIFs, their legend (:func:`draw_legend`) and the
fit plot. Fitted forces are solid arrows, ground-truth forces dashed arrows with hollow heads.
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
FINGER_NAMES = ("thumb", "index", "middle", "ring", "pinky")
ARROW_FRACTION = 0.6  # the clip's largest arrow, as a fraction of the side of the object's pixel box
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
        true_contacts_px, true_tips_px: (5, 2) ground-truth contact points and arrow tips (dashed,
            hollow heads), or None.
    """

    keypoints_px: np.ndarray
    contacts_px: np.ndarray | None = None
    force_tips_px: np.ndarray | None = None
    predicted_px: np.ndarray | None = None
    label: str = ""
    true_contacts_px: np.ndarray | None = None
    true_tips_px: np.ndarray | None = None

    def points(self) -> list[np.ndarray]:
        """Every point array drawn (for bounds and crops)."""
        return [a for a in (self.keypoints_px, self.contacts_px, self.force_tips_px, self.predicted_px,
                            self.true_contacts_px, self.true_tips_px) if a is not None]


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
    if overlay.true_contacts_px is not None and overlay.true_tips_px is not None:
        for k, (a, b) in enumerate(zip(overlay.true_contacts_px, overlay.true_tips_px)):
            _arrow(d, a, b, FINGER_COLOURS[k % 5], w, 2.5 * r, dashed=True)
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
                          predicted_px: np.ndarray | None = None, true_forces: np.ndarray | None = None,
                          true_contacts: np.ndarray | None = None) -> list[FrameOverlay]:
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
        true_forces, true_contacts: (T-1, 5, 3) world-frame N and (5, 3) object-frame m of the ground
            truth (drawn dashed; contacts default to ``contacts``), or None.
    """
    cam = annotation_camera.scaled(*frame_size)
    full = (annotation_camera.width, annotation_camera.height)
    world = object_to_world(np.asarray(contacts, float), poses[:, :3], poses[:, 3:7])  # (T, 5, 3)
    contacts_px = _project(cam, world)
    true_world = true_px = None
    if true_forces is not None:
        tc = contacts if true_contacts is None else true_contacts
        true_world = object_to_world(np.asarray(tc, float), poses[:, :3], poses[:, 3:7])
        true_px = _project(cam, true_world)
    out = []
    for t in range(len(poses)):
        tips = true_tips = None
        if forces is not None and t < len(forces):
            tips = _project(cam, world[t] + force_scale * np.asarray(forces[t], float))
        if true_forces is not None and t < len(true_forces):
            true_tips = _project(cam, true_world[t] + force_scale * np.asarray(true_forces[t], float))
        out.append(FrameOverlay(
            keypoints_px=rescale_px(keypoints_px[t], full, frame_size),
            contacts_px=contacts_px[t], force_tips_px=tips,
            predicted_px=None if predicted_px is None else rescale_px(predicted_px[t], full, frame_size),
            label=f"{t}", true_contacts_px=None if true_px is None else true_px[t], true_tips_px=true_tips))
    return out


def auto_force_scale(keypoints_px: np.ndarray, poses: np.ndarray, annotation_camera: Camera,
                     frame_size: tuple[int, int], arrows: list[tuple[np.ndarray, np.ndarray]],
                     fraction: float = ARROW_FRACTION, min_side: float = 24.0) -> float:
    """The arrow scale (m/N) at which the clip's longest drawn arrow spans ``fraction`` of the side of
    the object's pixel box (its keypoints' and contact points' extent over the clip, at least
    ``min_side`` frame px): arrows stay readable whether the forces are 0.1 N or 100 N, and the zoomed
    frame (:func:`zoom_box`) keeps the object at a readable size.

    Args:
        keypoints_px: (T, 10, 2) at the annotation camera's resolution.
        poses: (T, 7) world frame.
        arrows: (forces (T-1, 5, 3) N world frame, contacts (5, 3) object frame m) pairs to fit together
            (fit and ground truth share one scale, so their lengths compare).
    Returns 0.02 m/N when no arrow has a length (all forces zero or behind the camera).
    """
    cam = annotation_camera.scaled(*frame_size)
    full = (annotation_camera.width, annotation_camera.height)
    pts = [rescale_px(keypoints_px, full, frame_size).reshape(-1, 2)]
    worlds = []
    for forces, contacts in arrows:
        w = object_to_world(np.asarray(contacts, float), poses[:, :3], poses[:, 3:7])
        worlds.append((np.asarray(forces, float), w[:len(forces)]))
        pts.append(_project(cam, w).reshape(-1, 2))
    pts = np.concatenate(pts)
    pts = pts[np.isfinite(pts).all(axis=1)]
    side = max(float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0, min_side)
    target = fraction * side

    def longest(scale: float) -> float:
        out = 0.0
        for f, w in worlds:
            d = np.linalg.norm(_project(cam, w + scale * f) - _project(cam, w), axis=-1)
            d = d[np.isfinite(d)]
            out = max(out, float(d.max()) if len(d) else 0.0)
        return out

    # Projection is nonlinear in depth: a few secant steps from a small-arrow estimate converge.
    scale = 1e-3
    for _ in range(4):
        length = longest(scale)
        if not length > 0:
            return 0.02
        scale *= target / length
    return float(scale)


def overlay_bounds(overlays: list[FrameOverlay]) -> tuple[float, float, float, float] | None:
    """(x0, y0, x1, y1) frame-pixel box holding every finite point of the overlays, or None."""
    pts = [np.asarray(a, float).reshape(-1, 2) for o in overlays for a in o.points()]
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
                         move(overlay.predicted_px), overlay.label, move(overlay.true_contacts_px),
                         move(overlay.true_tips_px))
    return np.asarray(img), moved


def draw_legend(frame: np.ndarray, truth: bool = False) -> np.ndarray:
    """A copy of ``frame`` with the finger legend along its bottom edge: one swatch per finger in
    :data:`FINGER_COLOURS` with its name (the fit plot's legend uses the same names and colours), and
    "dashed: true" when ground truth is drawn."""
    img = Image.fromarray(np.ascontiguousarray(frame, dtype=np.uint8), "RGB")
    d = ImageDraw.Draw(img)
    h = 12
    y0 = img.height - h
    d.rectangle([0, y0, img.width, img.height], fill=(0, 0, 0))
    x = 2
    for name, colour in zip(FINGER_NAMES, FINGER_COLOURS):
        d.rectangle([x, y0 + 2, x + 7, y0 + 9], fill=colour)
        d.text((x + 10, y0), name, fill=colour)
        x += 12 + 6 * len(name) + 4
    if truth:
        d.text((x, y0), "dashed: true", fill=(255, 255, 255))
    return np.asarray(img)


def contact_sheet_png(frames: list[np.ndarray], titles: list[str] | None = None, cols: int = 5,
                      title: str = "") -> bytes:
    """A grid of frames as PNG bytes (no timestamp metadata); a standalone Figure, so pyplot's backend
    and its open figures are left alone."""
    from matplotlib.figure import Figure

    n = len(frames)
    cols = max(1, min(cols, n))
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(2.2 * cols, 2.2 * rows + (0.4 if title else 0)))
    axes = fig.subplots(rows, cols, squeeze=False)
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


def _arrow(d: ImageDraw.ImageDraw, a, b, colour, width: int, head: float, dashed: bool = False) -> None:
    """Solid arrow with a filled head, or (``dashed``) a dashed shaft with a hollow head."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return
    v = b - a
    n = np.linalg.norm(v)
    if not dashed:
        d.line([tuple(a), tuple(b)], fill=colour, width=width)
    if n < 1e-9:
        return
    u, perp = v / n, np.array([-v[1], v[0]]) / n
    h = min(head, 0.5 * n)
    if dashed:  # PIL draws no dashed lines: dashes of half a head, gaps as long
        dash = max(3.0, 0.5 * head)
        for s0 in np.arange(0.0, n - h, 2 * dash):
            d.line([tuple(a + s0 * u), tuple(a + min(s0 + dash, n - h) * u)], fill=colour, width=width)
    tri = [tuple(b), tuple(b - h * u + 0.5 * h * perp), tuple(b - h * u - 0.5 * h * perp)]
    if dashed:
        d.polygon(tri, outline=colour, width=max(1, width // 2 + 1))
    else:
        d.polygon(tri, fill=colour)
