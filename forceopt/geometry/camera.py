"""Pinhole camera with Brown–Conrady distortion (OpenCV's model), numpy and torch.

Frames: points are given in the camera frame, which is also the world frame (OpenCV axes: x right,
y down, z forward). Pixels are (u, v) at the camera's full resolution (1920×1080 for DatasetForce).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from forceopt.errors import ForceoptError


@dataclass(frozen=True)
class Camera:
    """Intrinsics (px) and distortion coefficients (OpenCV order k1, k2, p1, p2, k3)."""

    fx: float = 1068.993
    fy: float = 1070.420
    cx: float = 966.849
    cy: float = 551.915
    k1: float = 0.0712
    k2: float = -0.1126
    p1: float = 0.00442
    p2: float = 0.00234
    k3: float = 0.0395
    width: int = 1920
    height: int = 1080

    def __post_init__(self):
        vals = np.array([self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3])
        if not np.isfinite(vals).all() or self.fx <= 0 or self.fy <= 0:
            raise ForceoptError(f"camera: intrinsics must be finite with fx, fy > 0, got {self}")
        if self.width <= 0 or self.height <= 0:
            raise ForceoptError(f"camera: image size must be positive, got {self.width}x{self.height}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """(5,) OpenCV distortion vector (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ForceoptError(f"camera: unknown keys {sorted(unknown)}")
        return cls(**d)

    def scaled(self, width: int, height: int) -> Camera:
        """The same camera at another resolution (e.g. 224×224 network input): intrinsics rescaled."""
        sx, sy = width / self.width, height / self.height
        return Camera(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.k1, self.k2,
                      self.p1, self.p2, self.k3, width, height)

    def project(self, points):
        """Project camera-frame points to distorted pixels.

        Args:
            points: (..., 3) camera frame, metres; numpy array or torch tensor (differentiable).
        Returns:
            (..., 2) pixels (u, v), same type as ``points``. Points behind the camera (z <= 0) give
            meaningless pixels; callers mark them invisible.
        """
        u, v = self.project_xyz(points[..., 0], points[..., 1], points[..., 2])
        if isinstance(points, np.ndarray):
            return np.stack([u, v], axis=-1)
        import torch

        return torch.stack([u, v], dim=-1)

    def project_xyz(self, X, Y, Z):
        """Distorted pixel coordinates (u, v) of camera-frame coordinates X, Y, Z (m): the projection
        written once for numpy arrays, torch tensors and CasADi symbols alike (elementwise only)."""
        x = X / Z
        y = Y / Z
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return self.fx * xd + self.cx, self.fy * yd + self.cy

    def pixels_to_normalized(self, pixels: np.ndarray, iterations: int = 30) -> np.ndarray:
        """Undistort pixels (..., 2) to normalised image coordinates (..., 2) = (X/Z, Y/Z), numpy.

        Inverts :meth:`project` by the fixed-point iteration OpenCV's ``undistortPoints`` uses (no
        closed form exists); for the DatasetForce distortion it converges to < 1e-12 over the image.
        """
        pixels = np.asarray(pixels, dtype=float)
        xd = (pixels[..., 0] - self.cx) / self.fx
        yd = (pixels[..., 1] - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
            dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
            dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
            x, y = (xd - dx) / radial, (yd - dy) / radial
        return np.stack([x, y], axis=-1)

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """(...,) bool: pixel (..., 2) lies inside the image."""
        u, v = pixels[..., 0], pixels[..., 1]
        return (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)


DATASETFORCE_CAMERA = Camera()
