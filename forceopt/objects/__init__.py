"""Rigid objects: the :class:`RigidObject` value and the catalogue of objects."""

from forceopt.objects.rigid import N_KEYPOINTS, RigidObject

__all__ = ["N_KEYPOINTS", "RigidObject"]
