"""Objects shared by the simulator tests: a box, a cylinder and a pybullet_data mesh (the bunny,
whose inertia tensor is not diagonal in its own axes)."""

from __future__ import annotations

import os

import numpy as np
import pybullet_data
import pytest

from forceopt.objects.rigid import RigidObject
from forceopt.sim import BodyBatch, make_simulator

BACKENDS = ("pybullet", "torch", "casadi")


def roll(sim, obj, s, f, c, cfg, **kw):
    """``sim.rollout`` of B samples of one object (a BodyBatch of ``obj`` repeated); the states."""
    return sim.rollout(BodyBatch.from_objects([obj] * s.shape[0], cfg), s, f, c, **kw).states


@pytest.fixture(scope="session")
def box():
    return RigidObject.box("box", [0.12, 0.06, 0.2], 0.45)


@pytest.fixture(scope="session")
def cylinder():
    return RigidObject.cylinder("cylinder", 0.034, 0.10, 0.35)


@pytest.fixture(scope="session")
def bunny():
    obj = RigidObject.from_file("bunny", os.path.join(pybullet_data.getDataPath(), "bunny.obj"), 0.3,
                                scale=0.05)
    off = obj.inertia - np.diag(np.diag(obj.inertia))
    assert np.abs(off).max() > 1e-3 * np.abs(obj.inertia).max(), "the bunny must exercise a full inertia"
    return obj


@pytest.fixture(scope="session", params=["box", "cylinder", "bunny"])
def any_object(request):
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="session", params=BACKENDS)
def sim(request):
    return make_simulator(request.param)
