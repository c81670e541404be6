"""Rigid objects: the :class:`RigidObject` value and the catalogue of objects.

``get_object(name)`` builds any catalogued object: the procedural stand-ins for the paper's 8 YCB
objects (``standin_*``), novel pybullet_data objects (``novel_*``), or the real YCB meshes from an
``objects_16k`` folder. ``write_urdf`` exports an object for PyBullet with its exact mass properties.
"""

from forceopt.objects.catalogue import NOVEL_NAMES, STANDIN_NAMES, get_object, list_objects
from forceopt.objects.grasp import GraspRegion, graspable_face_mask, sample_grasp_points
from forceopt.objects.rigid import N_KEYPOINTS, RigidObject
from forceopt.objects.urdf import write_urdf
from forceopt.objects.ycb import load_ycb_object, read_keypoints_json
from forceopt.objects.ycb_table import YCB_EXTENTS_M, YCB_MASSES_KG, YCB_OBJECTS

__all__ = [
    "NOVEL_NAMES",
    "N_KEYPOINTS",
    "STANDIN_NAMES",
    "YCB_EXTENTS_M",
    "YCB_MASSES_KG",
    "YCB_OBJECTS",
    "GraspRegion",
    "RigidObject",
    "get_object",
    "graspable_face_mask",
    "list_objects",
    "load_ycb_object",
    "read_keypoints_json",
    "sample_grasp_points",
    "write_urdf",
]
