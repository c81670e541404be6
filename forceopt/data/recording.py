"""One recorded interaction video (a DatasetForce "clip_ind"), before it is cut into fixed-length sequences.

Shapes (N = frames in the recording, 10 keypoints, 5 contacts):
    timestamps:    N strings, ``str(datetime)`` as in DatasetForce, in time order, nominally 1/``fps``
                   apart; the reader checks the intervals (forceopt.data.timing) and refuses a clip
                   across a dropped frame, a duplicate or an uneven one.
    image_paths:   N paths relative to the dataset root (``images/<OBJECT>/image_*.jpeg``).
    keypoints_px:  (N, 10, 2) px at 1920×1080, NaN where not visible.
    visible:       (N, 10) bool (DatasetForce label ≤ 2 and coordinates present).
    poses:         (N, 7) annotated object pose [p(3), q(4) xyzw], world (camera) frame, p = COM.
    contacts:      (5, 3) object frame (origin at COM), m.
    gt_states:     (N, 13) true states (synthetic data only) or None.
    gt_forces:     (N-1, 5, 3) true world-frame forces, N, one per transition (synthetic only) or None.
    fingertips_px: (N, 5, 2) fingertip pixel annotations at 1920×1080, NaN where not visible, or None
                   (input of the contact-point annotation tool, supplementary eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from forceopt.conventions import N_CONTACTS, STATE_DIM
from forceopt.errors import ForceoptError, check_shape
from forceopt.objects.rigid import N_KEYPOINTS


@dataclass(frozen=True, eq=False)
class Recording:
    """An annotated video of one object and one grasp (see module docstring for shapes and units)."""

    object_name: str
    clip_ind: int
    split: str
    fps: int
    timestamps: tuple[str, ...]
    image_paths: tuple[str, ...]
    keypoints_px: np.ndarray
    visible: np.ndarray
    poses: np.ndarray
    contacts: np.ndarray
    gt_states: np.ndarray | None = None
    gt_forces: np.ndarray | None = None
    fingertips_px: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.timestamps)
        tag = f"recording {self.object_name}/{self.clip_ind}"
        if n < 2:
            raise ForceoptError(f"{tag}: needs at least 2 frames, got {n}")
        if len(self.image_paths) != n:
            raise ForceoptError(f"{tag}: {len(self.image_paths)} image paths for {n} timestamps")
        check_shape(f"{tag}: keypoints_px", self.keypoints_px, (n, N_KEYPOINTS, 2))
        check_shape(f"{tag}: visible", self.visible, (n, N_KEYPOINTS))
        check_shape(f"{tag}: poses", self.poses, (n, 7))
        check_shape(f"{tag}: contacts", self.contacts, (N_CONTACTS, 3))
        if self.gt_states is not None:
            check_shape(f"{tag}: gt_states", self.gt_states, (n, STATE_DIM))
        if self.gt_forces is not None:
            check_shape(f"{tag}: gt_forces", self.gt_forces, (n - 1, N_CONTACTS, 3))
        if self.fingertips_px is not None:
            check_shape(f"{tag}: fingertips_px", self.fingertips_px, (n, N_CONTACTS, 2))
        if np.isnan(self.keypoints_px[self.visible]).any():
            raise ForceoptError(f"{tag}: NaN coordinates in a visible keypoint")

    @property
    def n_frames(self) -> int:
        return len(self.timestamps)
