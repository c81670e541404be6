"""One annotated clip: what every command after the reader consumes.

Shapes (T = number of video frames in the clip, K = 5 contacts, 10 keypoints):
    keypoints_px: (T, 10, 2) pixels (u, v) at the camera's resolution (1920×1080); invisible entries
                  hold NaN and must be ignored through ``visible``.
    visible:      (T, 10) bool.
    state0:       (13,) initial state [p, q(xyzw), v, ω], world (camera) frame, p = COM.
    contacts:     (5, 3) contact points in the object frame (origin at COM), m.
    gt_states:    (T, 13) or None — true states at every frame (synthetic data only).
    gt_forces:    (T-1, 5, 3) or None — true world-frame forces, N, one per frame transition.
    poses:        (T, 7) or None — per-frame [p, q(xyzw)] from the dataset's pose annotation (PnP).
    fingertips_px:(T, 5, 2) or None — fingertip pixel annotations (NaN where not visible).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from forceopt.conventions import N_CONTACTS, STATE_DIM, UNRECORDED_FORCE_FRAME
from forceopt.errors import ForceoptError, check_finite, check_shape
from forceopt.geometry.camera import Camera
from forceopt.objects.rigid import N_KEYPOINTS, RigidObject

SPLITS = ("train", "val", "test")


@dataclass(frozen=True, eq=False)
class Sequence:
    """An annotated interaction clip (see the module docstring for shapes, frames and units)."""

    id: str
    object: RigidObject
    camera: Camera
    gravity: np.ndarray
    fps: int
    frames: tuple[str, ...]
    keypoints_px: np.ndarray
    visible: np.ndarray
    state0: np.ndarray
    contacts: np.ndarray
    split: str = "train"
    timestamps: tuple[str, ...] = ()
    poses: np.ndarray | None = None
    gt_states: np.ndarray | None = None
    gt_forces: np.ndarray | None = None
    fingertips_px: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    force_frame: str = UNRECORDED_FORCE_FRAME  # the frame each frame's forces are held in
    # (SimConfig.force_frame): the dataset's own when its config records one (synthetic data: "body" by
    # default), else DatasetForce's, the world frame

    def __post_init__(self):
        T = len(self.frames)
        if T < 2:
            raise ForceoptError(f"sequence {self.id}: needs at least 2 frames, got {T}")
        check_shape(f"sequence {self.id}: keypoints_px", self.keypoints_px, (T, N_KEYPOINTS, 2))
        check_shape(f"sequence {self.id}: visible", self.visible, (T, N_KEYPOINTS))
        if self.visible.dtype != bool:
            raise ForceoptError(f"sequence {self.id}: visible must be a bool array")
        check_finite(f"sequence {self.id}: keypoints_px (visible entries)", self.keypoints_px[self.visible])
        check_shape(f"sequence {self.id}: state0", self.state0, (STATE_DIM,))
        check_finite(f"sequence {self.id}: state0", self.state0)
        check_shape(f"sequence {self.id}: contacts", self.contacts, (N_CONTACTS, 3))
        check_finite(f"sequence {self.id}: contacts", self.contacts)
        check_shape(f"sequence {self.id}: gravity", np.asarray(self.gravity), (3,))
        if self.split not in SPLITS:
            raise ForceoptError(f"sequence {self.id}: split must be one of {SPLITS}, got {self.split!r}")
        if self.poses is not None:
            check_shape(f"sequence {self.id}: poses", self.poses, (T, 7))
        if self.gt_states is not None:
            check_shape(f"sequence {self.id}: gt_states", self.gt_states, (T, STATE_DIM))
        if self.gt_forces is not None:
            check_shape(f"sequence {self.id}: gt_forces", self.gt_forces, (T - 1, N_CONTACTS, 3))

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def has_ground_truth(self) -> bool:
        return self.gt_forces is not None and self.gt_states is not None
