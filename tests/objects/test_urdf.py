"""URDF export round trip through PyBullet: mass and inertia as Bullet reads them."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from forceopt.objects import RigidObject, get_object, write_urdf
from tests.common import assert_close


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _load(path, cid):
    return p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)


def test_diagonal_inertia_round_trip(tmp_path, client):
    obj = RigidObject.box("box 1", (0.1, 0.2, 0.3), 0.5)
    path = write_urdf(obj, tmp_path / "out")
    assert path.exists() and (path.parent / "box_1.obj").exists()
    info = p.getDynamicsInfo(_load(path, client), -1, physicsClientId=client)
    assert info[0] == pytest.approx(0.5, rel=1e-15)
    assert_close(np.array(info[2]), np.diag(obj.inertia), rtol=1e-12, what="local inertia diagonal")
    assert_close(np.sort(info[2]), obj.principal_inertia()[0], rtol=1e-12, what="principal moments")
    assert_close(np.array(info[3]), np.zeros(3), atol=1e-12, what="inertial origin at the COM")


def test_full_tensor_round_trip_as_principal_frame(tmp_path, client):
    obj = get_object("standin_048_hammer")  # products of inertia are non-zero
    assert np.abs(obj.inertia - np.diag(np.diag(obj.inertia))).max() > 1e-7
    info = p.getDynamicsInfo(_load(write_urdf(obj, tmp_path), client), -1, physicsClientId=client)
    assert info[0] == pytest.approx(obj.mass, rel=1e-15)
    R = Rotation.from_quat(info[4]).as_matrix()
    assert_close(R @ np.diag(info[2]) @ R.T, obj.inertia, atol=1e-15, rtol=1e-9, what="full tensor")
