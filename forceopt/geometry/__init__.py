"""Rotations (quaternions xyzw), the distorted pinhole camera, and keypoint projection."""

from forceopt.geometry.camera import DATASETFORCE_CAMERA, Camera

__all__ = ["DATASETFORCE_CAMERA", "Camera"]
