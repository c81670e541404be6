"""Every bad input gives a one-line ForceoptError naming the input and what is wrong, on every backend."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forceopt.errors import ForceoptError
from forceopt.objects.rigid import RigidObject
from forceopt.sim import CompatConfig, SimConfig, make_simulator
from forceopt.sim.finite_diff import FDSteps, fd_frame_jacobian
from forceopt.sim.scenarios import random_scenario
from tests.common import rng
from tests.sim.conftest import roll


def _unit_state():
    s = np.zeros(13)
    s[6] = 1.0
    return s


@pytest.fixture()
def inputs(box):
    sc = random_scenario(box, 4, rng(0))
    return sc.state0.copy(), sc.forces.copy(), sc.contacts.copy()


def _raises(match, fn, *args, **kw):
    with pytest.raises(ForceoptError, match=match) as info:
        fn(*args, **kw)
    assert "\n" not in str(info.value)
    return str(info.value)


def test_unknown_backend_lists_valid_names():
    msg = _raises("unknown name 'mujoco'", make_simulator, "mujoco")
    assert "pybullet" in msg and "torch" in msg


def test_wrong_shapes_name_expected_and_actual(sim, box, inputs):
    s, f, c = inputs
    cfg = SimConfig()
    _raises(r"state0: expected shape \(13\), got \(12,\)", sim.rollout_object, box, s[:12], f, c, cfg)
    _raises(r"forces: expected shape \(N, N, 3\), got \(4, 5, 2\)", sim.rollout_object, box, s, f[..., :2], c, cfg)
    _raises(r"forces: expected shape \(N, N, 3\), got \(5, 3\)", sim.rollout_object, box, s, f[0], c, cfg)
    _raises(r"contacts: expected shape \(5, 3\), got \(4, 3\)", sim.rollout_object, box, s, f, c[:4], cfg)
    _raises(r"forces: expected 2 frames \(one per state\), got 4", sim.step_frames_object, box,
            np.stack([s, s]), f[:, :, :], c, cfg)


def test_non_finite_inputs(sim, box, inputs):
    s, f, c = inputs
    cfg = SimConfig()
    bad_f = f.copy()
    bad_f[2, 1, 0] = np.nan
    _raises(r"forces: non-finite value nan at index \(2, 1, 0\)", sim.rollout_object, box, s, bad_f, c, cfg)
    bad_s = s.copy()
    bad_s[8] = np.inf
    _raises(r"state0: non-finite value inf at index \(8,\)", sim.rollout_object, box, bad_s, f, c, cfg)
    bad_c = c.copy()
    bad_c[0, 0] = -np.inf
    _raises(r"contacts: non-finite value -inf at index \(0, 0\)", sim.rollout_object, box, s, f, bad_c, cfg)


def test_non_unit_quaternion(sim, box, inputs):
    s, f, c = inputs
    s[3:7] *= 1.5
    _raises(r"state0: quaternion \(entries 3:7\) must be unit, got norm 1.5", sim.rollout_object, box, s, f, c,
            SimConfig())


def test_non_positive_mass(sim, box, inputs):
    s, f, c = inputs
    _raises(r"mass: must be a positive finite number, got 0.0", RigidObject.box, "b", [0.1, 0.1, 0.1], 0.0)
    _raises(r"compat.mass_override: must be a positive finite number, got -1", sim.rollout_object, box, s, f, c,
            SimConfig(compat=CompatConfig(mass_override=-1.0)))


def test_unknown_collision_shape():
    _raises(r"compat.collision_shape: expected one of urdf, hull, got 'sdf'", CompatConfig, collision_shape="sdf")


def test_fps_must_divide_sim_rate():
    _raises(r"fps: 7 does not divide the simulation rate 240 Hz", SimConfig, fps=7)
    _raises(r"fps: must be a positive integer", SimConfig, fps=0)


def test_sim_rate_below_the_tested_rates_refused():
    """Every backend is tested against PyBullet at 60, 120 and 240 Hz (Bullet's π/4 angular-motion
    limit replicated); slower rates are refused with one line naming the input."""
    _raises(r"sim_hz: 59 Hz is below 60 Hz, the slowest rate at which every backend is tested", SimConfig,
            fps=59, sim_hz=59)
    _raises(r"sim_hz: 30 Hz is below 60 Hz", SimConfig, fps=30, sim_hz=30)
    assert SimConfig(fps=30, sim_hz=60).substeps == 2
    assert SimConfig(fps=20, sim_hz=220).substeps == 11


def test_rollout_that_becomes_non_finite_names_the_frame(sim, box, inputs):
    """Finite forces that overflow once multiplied (compat ×4): +inf and −inf cancel into NaN."""
    s, f, c = inputs
    f[2, 0] = [1e308, 0.0, 0.0]
    f[2, 1] = [-1e308, 0.0, 0.0]
    _raises(r"rollout: the state became non-finite at frame 3 \(after the forces of frame 2\)",
            sim.rollout_object, box, s, f, c, SimConfig(compat=CompatConfig()))


def test_bad_fd_steps_and_config():
    _raises(r"FDSteps.contact: must be a positive finite number", FDSteps, contact=0.0)
    with pytest.raises(ForceoptError, match="config: expected a SimConfig"):
        fd_frame_jacobian(make_simulator("pybullet"), RigidObject.box("b", [0.1] * 3, 0.3), _unit_state(),
                          np.zeros((5, 3)), np.zeros((5, 3)), {"fps": 30})


def test_rollout_torch_checks_shapes(box, inputs):
    s, f, c = inputs
    rep = make_simulator("torch")
    _raises(r"state0: expected shape \(2, 13\), got \(1, 13\)", roll, rep, box,
            torch.tensor(s[None]), torch.tensor(np.stack([f, f])), torch.tensor(c), SimConfig())
    _raises(r"contacts: expected shape \(1, 5, 3\), got \(1, 4, 3\)", roll, rep, box,
            torch.tensor(s[None]), torch.tensor(f[None]), torch.tensor(c[None, :4]), SimConfig())
