"""Every backend is a Simulator, and its frame model a FrameModel that steps as the backend does."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.sim import SIMULATORS, FrameModel, SimConfig, Simulator, make_simulator
from tests.common import assert_close


@pytest.mark.parametrize("name", SIMULATORS)
def test_every_backend_has_the_whole_interface(name, box):
    sim = make_simulator(name)
    assert isinstance(sim, Simulator)
    cfg = SimConfig()
    model = sim.frame_model(box, cfg)
    assert isinstance(model, FrameModel) and model.name == name
    rng = np.random.default_rng(0)
    state = np.r_[0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, rng.normal(size=6) * 0.1]
    forces, contacts = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)) * 0.03
    nxt = model.step(state, forces, contacts)
    assert_close(nxt, sim.step_frame_object(box, state, forces, contacts, cfg), atol=0)
    lin = model.linearise(state, forces, contacts)
    assert lin.d_state.shape == (13, 13) and lin.d_force.shape == lin.d_contact.shape == (13, 15)
    assert_close(lin.next_state, nxt, atol=1e-12)
