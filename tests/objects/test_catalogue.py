"""Catalogue objects: closed meshes, the DESIGN masses, trimesh's inertia, surface keypoints, sizes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from forceopt.errors import ForceoptError
from forceopt.objects import (
    NOVEL_NAMES,
    STANDIN_NAMES,
    YCB_EXTENTS_M,
    get_object,
    list_objects,
    sample_grasp_points,
)
from tests.common import assert_close, rng

ALL = list(STANDIN_NAMES) + list(NOVEL_NAMES)
# DESIGN.md §6, typed in again here so the test does not trust the package's own table
DESIGN_MASS = {"019_pitcher_base": 0.178, "021_bleach_cleanser": 1.131, "027_skillet": 0.950,
               "035_power_drill": 0.895, "048_hammer": 0.665, "072-a_toy_airplane": 0.570,
               "005_tomato_soup_can": 0.349, "006_mustard_bottle": 0.603}


def test_list_objects_kinds():
    assert list_objects("standin") == list(STANDIN_NAMES)
    assert len(STANDIN_NAMES) == 8 and all(n.startswith("standin_") for n in STANDIN_NAMES)
    assert {n[len("standin_"):] for n in STANDIN_NAMES} == set(DESIGN_MASS)
    assert list_objects("all") == ALL
    assert len(NOVEL_NAMES) >= 4
    with pytest.raises(ForceoptError, match="kind"):
        list_objects("toys")


@pytest.mark.parametrize("name", ALL)
def test_mass_properties_match_trimesh(name):
    obj = get_object(name)
    assert obj.mesh.is_watertight and obj.mesh.is_winding_consistent and obj.mesh.volume > 0
    if name in STANDIN_NAMES:
        assert obj.mass == pytest.approx(DESIGN_MASS[name[len("standin_"):]], rel=1e-12)
    # independent recomputation from the object-frame mesh at the object's mass
    ref = obj.mesh.copy()
    ref.density = obj.mass / ref.volume
    assert_close(ref.center_mass, np.zeros(3), atol=1e-8, what="COM at origin (m)")
    assert_close(obj.inertia, ref.moment_inertia, atol=1e-12, rtol=1e-9, what="inertia")
    assert np.linalg.eigvalsh(obj.inertia).min() > 0


@pytest.mark.parametrize("name", ALL)
def test_keypoints_distinct_and_on_surface(name):
    obj = get_object(name)
    kp = obj.keypoints
    assert kp.shape == (10, 3) and len(set(obj.keypoint_names)) == 10
    pair = np.linalg.norm(kp[:, None] - kp[None], axis=-1) + np.eye(10)
    assert pair.min() > 0.01, f"keypoints closer than 1 cm: {pair.min():.4f} m"
    _, dist, _ = trimesh.proximity.closest_point(obj.mesh, kp)
    assert dist.max() <= 1e-6


@pytest.mark.parametrize("name", ALL)
def test_keypoints_identify_the_pose(name):
    # no proper rotation but the identity maps the keypoint set onto itself (as a set, up to 2 mm):
    # check the 24 axis-permuting rotations and 200 random ones
    from scipy.spatial.transform import Rotation

    kp = get_object(name).keypoints
    rots = Rotation.concatenate([Rotation.create_group("O"), Rotation.random(200, random_state=rng(0))])
    for R in rots[rots.magnitude() > 1e-6]:
        d = np.linalg.norm(R.apply(kp)[:, None] - kp[None], axis=-1).min(axis=1)
        assert d.max() > 2e-3, f"rotation {R.as_rotvec()} maps the keypoints onto themselves"


@pytest.mark.parametrize("name", STANDIN_NAMES)
def test_standin_size_colours_and_grasp_regions(name):
    obj = get_object(name)
    ycb = name[len("standin_"):]
    nominal = np.array(YCB_EXTENTS_M[ycb])
    assert_close(obj.mesh.extents, nominal, rtol=0.25, what="bounding extents")
    colours = np.unique(obj.mesh.visual.face_colors, axis=0)
    assert len(colours) >= 3, "parts must be coloured apart"
    assert obj.grasp_regions, "every stand-in has somewhere to hold it"
    pts, normals = sample_grasp_points(obj.mesh, obj.grasp_regions, 200, rng(1))
    assert pts.shape == (200, 3) and normals.shape == (200, 3)
    inside = np.zeros(200, dtype=bool)
    for region in obj.grasp_regions:
        inside |= region.contains(pts)
    assert inside.all()
    _, dist, _ = trimesh.proximity.closest_point(obj.mesh, pts)
    assert dist.max() < 1e-9
    assert obj.mesh.contains(pts + 1e-4 * normals).all(), "normals must point into the object"


def test_standins_are_labelled_as_standins():
    from forceopt.objects import standins

    assert "STAND-INS" in standins.__doc__ and "not the real" in standins.__doc__


def test_unknown_name_lists_close_matches():
    with pytest.raises(ForceoptError, match="did you mean 'standin_048_hammer'"):
        get_object("standin_048_hamer")
    with pytest.raises(ForceoptError, match="objects_root"):
        get_object("048_hammer")


def test_objects_are_cached_and_grasp_regions_survive_with_mass():
    a, b = get_object("standin_048_hammer"), get_object("standin_048_hammer")
    assert a is b
    heavy = a.with_mass(2 * a.mass)
    assert heavy.grasp_regions == a.grasp_regions
    assert_close(heavy.inertia, 2 * a.inertia, rtol=1e-15)
