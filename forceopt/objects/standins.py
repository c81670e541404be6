"""Procedural STAND-INS for the paper's 8 YCB objects (not the real scanned meshes).

Each stand-in is a watertight union of coloured primitives with roughly the real object's dimensions
(:data:`forceopt.objects.ycb_table.YCB_EXTENTS_M`) and its real mass (uniform density — a real hammer's
steel head makes its true COM sit higher than this one's), 10 named keypoints on the surface placed
asymmetrically so a pose is identifiable from them, and the graspable regions a synthetic hand uses.
Use them where the DatasetForce meshes are unavailable; load the real ones with
:func:`forceopt.objects.ycb.load_ycb_object`.

Assembly frame (before the COM shift): z up for upright objects, the base at z = 0, metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from forceopt.objects import composite as c
from forceopt.objects.grasp import GraspRegion
from forceopt.objects.rigid import RigidObject
from forceopt.objects.ycb_table import YCB_MASSES_KG

STANDIN_PREFIX = "standin_"

RED, GREEN, BLUE = (200, 30, 30, 255), (30, 160, 60, 255), (40, 70, 200, 255)
YELLOW, WHITE, BLACK = (235, 200, 20, 255), (235, 235, 235, 255), (25, 25, 25, 255)
GREY, STEEL, WOOD = (110, 110, 115, 255), (170, 170, 180, 255), (180, 130, 70, 255)
X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class StandinDesign:
    """What a stand-in is made of, in its assembly frame (m).

    Attributes:
        parts: coloured closed primitives; their union is the mesh.
        keypoints: 10 (name, approximate (3,) position); snapped onto the union's surface.
        grasp_regions: where a hand may hold it.
    """

    parts: list[c.Part]
    keypoints: list[tuple[str, tuple[float, float, float]]]
    grasp_regions: tuple[GraspRegion, ...]


def _ring(r: float, deg: float, z: float) -> tuple[float, float, float]:
    a = np.deg2rad(deg)
    return (r * np.cos(a), r * np.sin(a), z)


def tomato_soup_can() -> StandinDesign:
    r, h = 0.0335, 0.102
    parts = [c.cylinder(r, h, (0, 0, h / 2), Z, RED),
             c.cylinder(0.030, 0.003, (0, 0, h + 0.0005), Z, STEEL),  # lid, slightly raised
             c.box((0.004, 0.025, 0.030), (r, 0, 0.060), GREEN)]  # asymmetric label marker
    kps = [("lid_center", (0, 0, h + 0.002)), ("top_rim_000", _ring(r, 0, h)),
           ("top_rim_120", _ring(r, 120, h)), ("top_rim_240", _ring(r, 240, h)),
           ("bottom_rim_060", _ring(r, 60, 0)), ("bottom_rim_180", _ring(r, 180, 0)),
           ("bottom_rim_300", _ring(r, 300, 0)), ("bottom_center", (0, 0, 0)),
           ("label_marker", (r + 0.002, 0, 0.060)), ("side_mid_090", _ring(r, 90, 0.040))]
    return StandinDesign(parts, kps, (GraspRegion((0, 0, h / 2), Z, 0.045, 0.045, "body"),))


def mustard_bottle() -> StandinDesign:
    w, d, hb = 0.096, 0.058, 0.150
    parts = [c.box((w, d, hb), (0, 0, hb / 2), YELLOW),
             c.cylinder(0.016, 0.022, (0.015, 0, hb + 0.010), Z, YELLOW),  # neck, off-centre
             c.cone(0.014, 0.024, (0.015, 0, hb + 0.0175), Z, RED),  # cap, apex at 0.1915
             c.box((0.060, 0.003, 0.070), (0, d / 2, 0.070), BLUE)]  # label on the +y face
    kps = [("cap_tip", (0.015, 0, 0.1915)), ("neck_front", (0.015, 0.016, hb + 0.012)),
           ("shoulder_left_front", (-w / 2, d / 2, hb)), ("shoulder_right_back", (w / 2, -d / 2, hb)),
           ("base_left_back", (-w / 2, -d / 2, 0)), ("base_right_front", (w / 2, d / 2, 0)),
           ("base_center", (0, 0, 0)), ("label_center", (0, d / 2 + 0.0015, 0.070)),
           ("side_left_mid", (-w / 2, 0, 0.075)), ("top_face_left", (-0.030, 0, hb))]
    return StandinDesign(parts, kps, (GraspRegion((0, 0, 0.075), Z, 0.070, 0.060, "body"),))


def pitcher_base() -> StandinDesign:
    r, h = 0.054, 0.235
    parts = [c.cylinder(r, h, (0, 0, h / 2), Z, BLUE),
             c.cylinder(0.011, 0.150, (-0.099, 0, 0.130), Z, GREY),  # handle bar
             c.cylinder(0.011, 0.055, (-0.0775, 0, 0.200), X, GREY),  # upper strut
             c.cylinder(0.011, 0.055, (-0.0775, 0, 0.060), X, GREY),  # lower strut
             c.box((0.030, 0.040, 0.020), (0.059, 0, 0.225), WHITE)]  # spout
    kps = [("spout_tip", (0.074, 0, 0.225)), ("handle_top", (-0.099, 0, 0.205)),
           ("handle_bottom", (-0.110, 0, 0.060)), ("handle_mid_outer", (-0.110, 0, 0.130)),
           ("rim_left", (0, r, h)), ("rim_right", (0, -r, h)), ("rim_back_right", _ring(r, 225, h)),
           ("base_front", (r, 0, 0)), ("base_left", (0, r, 0)), ("base_center", (0, 0, 0))]
    return StandinDesign(parts, kps, (GraspRegion((-0.099, 0, 0.130), Z, 0.075, 0.022, "handle"),))


def bleach_cleanser() -> StandinDesign:
    w, d, hb = 0.102, 0.068, 0.190
    parts = [c.box((w, d, hb), (0, 0, hb / 2), WHITE),
             c.cylinder(0.020, 0.030, (0.025, 0, hb + 0.010), Z, WHITE),  # neck, off-centre
             c.cylinder(0.017, 0.037, (0.025, 0, 0.2325), Z, RED),  # cap, top at 0.251
             c.box((0.080, 0.003, 0.100), (0, d / 2, 0.090), BLUE)]  # label on the +y face
    kps = [("cap_top", (0.025, 0, 0.251)), ("cap_side", (0.042, 0, 0.230)),
           ("shoulder_left_front", (-w / 2, d / 2, hb)), ("shoulder_right_back", (w / 2, -d / 2, hb)),
           ("base_left_back", (-w / 2, -d / 2, 0)), ("base_right_front", (w / 2, d / 2, 0)),
           ("base_center", (0, 0, 0)), ("label_center", (0, d / 2 + 0.0015, 0.090)),
           ("side_left_mid", (-w / 2, 0, 0.100)), ("top_face_left", (-0.030, 0, hb))]
    return StandinDesign(parts, kps, (GraspRegion((0, 0, 0.095), Z, 0.090, 0.065, "body"),))


def skillet() -> StandinDesign:
    r, h = 0.135, 0.040
    parts = [c.cylinder(r, h, (0, 0, h / 2), Z, GREY, sections=64),
             c.cylinder(0.120, 0.003, (0, 0, h), Z, STEEL, sections=64),  # cooking surface
             c.box((0.200, 0.030, 0.020), (0.230, 0, 0.030), BLACK),  # handle along +x
             c.box((0.020, 0.020, 0.012), (0, 0.100, h + 0.004), RED)]  # marker: top vs bottom
    kps = [("handle_end", (0.330, 0, 0.030)), ("handle_root_top", (0.150, 0, 0.040)),
           ("handle_mid_side", (0.240, 0.015, 0.030)), ("rim_front", (-r, 0, h)),
           ("rim_left", (0, r, h)), ("rim_right", (0, -r, h)), ("base_rim_back_left", _ring(r, 135, 0)),
           ("bottom_center", (0, 0, 0)), ("marker_top", (0, 0.100, h + 0.010)),
           ("surface_center", (0, 0, h + 0.0015))]
    return StandinDesign(parts, kps, (GraspRegion((0.240, 0, 0.030), X, 0.090, 0.030, "handle"),))


def power_drill() -> StandinDesign:
    zb = 0.155  # barrel axis height
    parts = [c.cylinder(0.0285, 0.150, (0, 0, zb), X, GREEN),  # barrel / motor housing
             c.cylinder(0.016, 0.036, (0.092, 0, zb), X, STEEL),  # chuck
             c.box((0.040, 0.045, 0.110), (-0.020, 0, 0.085), BLACK),  # pistol grip
             c.box((0.090, 0.057, 0.035), (-0.010, 0, 0.0175), GREY),  # battery pack
             c.box((0.014, 0.015, 0.020), (0.004, 0, 0.115), RED)]  # trigger
    kps = [("chuck_tip", (0.110, 0, zb)), ("barrel_rear", (-0.075, 0, zb)),
           ("barrel_top", (0.030, 0, zb + 0.0285)), ("trigger", (0.011, 0, 0.115)),
           ("grip_back", (-0.040, 0, 0.090)), ("battery_front_left", (0.035, 0.0285, 0)),
           ("battery_back_right", (-0.055, -0.0285, 0)), ("battery_front_top_right", (0.035, -0.0285, 0.035)),
           ("barrel_side_left", (0, 0.0285, zb)), ("grip_side_left", (-0.020, 0.0225, 0.070))]
    return StandinDesign(parts, kps, (GraspRegion((-0.020, 0, 0.085), Z, 0.055, 0.040, "handle"),))


def hammer() -> StandinDesign:
    tilt = np.array([[np.cos(0.35), 0, np.sin(0.35)], [0, 1, 0], [-np.sin(0.35), 0, np.cos(0.35)]])
    parts = [c.cylinder(0.014, 0.305, (0, 0, 0.1525), Z, WOOD),  # handle
             c.cylinder(0.017, 0.120, (0, 0, 0.070), Z, BLACK),  # rubber grip
             c.box((0.060, 0.030, 0.030), (0, 0, 0.315), STEEL),  # head
             c.cylinder(0.015, 0.035, (0.0425, 0, 0.315), X, STEEL),  # striking face
             c.box((0.055, 0.020, 0.010), (-0.050, 0, 0.313), GREY, rotation=tilt)]  # claw, drooping
    kps = [("handle_end", (0, 0, 0.010)), ("grip_top", (0.017, 0, 0.130)), ("handle_neck", (0.014, 0, 0.260)),
           ("head_top", (0.010, 0, 0.330)), ("strike_face", (0.060, 0, 0.315)), ("claw_tip", (-0.076, 0, 0.300)),
           ("head_side_left", (0, 0.015, 0.315)), ("head_bottom_front", (0.022, 0, 0.300)),
           ("grip_side_right", (0, -0.017, 0.050)), ("handle_mid_back", (-0.014, 0, 0.200))]
    return StandinDesign(parts, kps, (GraspRegion((0, 0, 0.100), Z, 0.100, 0.030, "handle"),))


def toy_airplane() -> StandinDesign:
    zf = 0.070  # fuselage axis height
    parts = [c.cylinder(0.030, 0.220, (0, 0, zf), X, WHITE),  # fuselage
             c.cone(0.030, 0.050, (0.110, 0, zf), X, YELLOW),  # nose
             c.box((0.060, 0.280, 0.010), (0.010, 0, 0.065), RED),  # wings
             c.box((0.035, 0.100, 0.008), (-0.095, 0, 0.075), BLUE),  # tail plane
             c.box((0.040, 0.006, 0.075), (-0.090, 0, 0.128), BLUE),  # fin, top at 0.1655
             c.box((0.006, 0.006, 0.040), (0.030, 0.020, 0.035), GREY),  # left strut
             c.box((0.006, 0.006, 0.040), (0.030, -0.020, 0.035), GREY),  # right strut
             c.cylinder(0.015, 0.010, (0.030, 0.020, 0.015), Y, BLACK),  # left wheel
             c.cylinder(0.015, 0.010, (0.030, -0.020, 0.015), Y, BLACK)]  # right wheel
    kps = [("nose_tip", (0.160, 0, zf)), ("left_wingtip", (0.010, 0.140, 0.065)),
           ("right_wingtip", (0.010, -0.140, 0.065)), ("fin_top", (-0.090, 0, 0.1655)),
           ("tail_left", (-0.095, 0.050, 0.075)), ("tail_right_rear", (-0.1125, -0.050, 0.075)),
           ("left_wheel_bottom", (0.030, 0.020, 0)), ("right_wheel_front", (0.045, -0.020, 0.015)),
           ("fuselage_top", (0.050, 0, zf + 0.030)), ("fuselage_rear", (-0.110, 0, zf))]
    return StandinDesign(parts, kps, (GraspRegion((0, 0, zf), X, 0.100, 0.040, "body"),))


STANDIN_DESIGNS: dict[str, Callable[[], StandinDesign]] = {
    "019_pitcher_base": pitcher_base,
    "021_bleach_cleanser": bleach_cleanser,
    "027_skillet": skillet,
    "035_power_drill": power_drill,
    "048_hammer": hammer,
    "072-a_toy_airplane": toy_airplane,
    "005_tomato_soup_can": tomato_soup_can,
    "006_mustard_bottle": mustard_bottle,
}
"""YCB name -> design function, for every stand-in."""


def build_standin(ycb_name: str) -> RigidObject:
    """The stand-in RigidObject for a YCB object name (e.g. "048_hammer"), named ``standin_<name>``.

    Mesh, keypoints and grasp regions are in the object frame (assembly axes, origin at the COM);
    the mass is the real object's (YCB_MASSES_KG), with uniform density.
    """
    design = STANDIN_DESIGNS[ycb_name]()
    name = STANDIN_PREFIX + ycb_name
    mesh = c.union(design.parts, name)
    kp = c.snap_to_surface(mesh, [p for _, p in design.keypoints])
    obj = RigidObject.from_mesh(name, mesh, YCB_MASSES_KG[ycb_name], kp,
                                tuple(n for n, _ in design.keypoints))
    regions = tuple(r.translated(-obj.com_in_mesh) for r in design.grasp_regions)
    return replace(obj, grasp_regions=regions)
