"""The torch replica reproduces PyBullet to 1e-9 in every state entry (quaternions up to sign)."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
import torch

from forceopt.sim import CompatConfig, SimConfig, make_simulator
from forceopt.sim.scenarios import random_scenario
from tests.sim.conftest import roll
from tests.common import assert_close, assert_states_close, rng

N_FRAMES = 30


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_replica_matches_pybullet_30_frames(any_object, seed):
    sc = random_scenario(any_object, N_FRAMES, rng(seed))
    cfg = SimConfig()
    ref = make_simulator("pybullet").rollout_object(any_object, sc.state0, sc.forces, sc.contacts, cfg)
    rep = make_simulator("torch").rollout_object(any_object, sc.state0, sc.forces, sc.contacts, cfg)
    assert ref.shape == rep.shape == (N_FRAMES + 1, 13)
    # The motion is not trivial: the body turns and moves.
    assert np.abs(ref[-1, :3] - ref[0, :3]).max() > 0.05
    assert_states_close(rep, ref, atol=1e-9, what=f"{any_object.name} replica vs pybullet")


DAMPING_ONLY = CompatConfig(impulse=False, mass_override=None, gravity_magnitude=None, force_multiplier=1.0)


@pytest.mark.parametrize("compat", [CompatConfig(), DAMPING_ONLY], ids=["authors", "damping_only"])
def test_replica_matches_pybullet_compat(any_object, compat):
    """Compat mode (impulse, mass override, |g| = 1, ×4 forces, Bullet's damping law) in both backends.
    Forces are scaled down by the multiplier and the mass ratio so the motion stays hand-like."""
    scale = 0.25 * compat.mass_override / any_object.mass if compat.mass_override else 1.0
    sc = random_scenario(any_object, N_FRAMES, rng(7), force_scale=scale)
    cfg = SimConfig(compat=compat)
    ref = make_simulator("pybullet").rollout_object(any_object, sc.state0, sc.forces, sc.contacts, cfg)
    rep = make_simulator("torch").rollout_object(any_object, sc.state0, sc.forces, sc.contacts, cfg)
    assert_states_close(rep, ref, atol=1e-9, what=f"{any_object.name} compat replica vs pybullet")


def test_velocity_clamp_replicated(box):
    """btMultiBody clamps each world component of v and ω to ±100 after every substep."""
    sc = random_scenario(box, 3, rng(3))
    state0 = sc.state0.copy()
    state0[7:10] = [150.0, -120.0, 20.0]
    state0[10:13] = [0.0, 0.0, 130.0]
    cfg = SimConfig(gravity=(0.0, 0.0, 0.0))
    ref = make_simulator("pybullet").rollout_object(box, state0, np.zeros_like(sc.forces), sc.contacts, cfg)
    rep = make_simulator("torch").rollout_object(box, state0, np.zeros_like(sc.forces), sc.contacts, cfg)
    assert_close(ref[1, 7:10], [100.0, -100.0, 20.0], atol=1e-12, what="clamped v")
    assert_states_close(rep, ref, atol=1e-9, what="clamped rollout")


def test_batch_equals_single_runs(bunny):
    """B sequences in one batched call equal B separate calls (per-sequence contacts too)."""
    gen = rng(11)
    scs = [random_scenario(bunny, 6, gen) for _ in range(5)]
    rep = make_simulator("torch")
    cfg = SimConfig()
    batched = roll(rep, bunny, torch.tensor(np.stack([s.state0 for s in scs])),
                   torch.tensor(np.stack([s.forces for s in scs])),
                   torch.tensor(np.stack([s.contacts for s in scs])), cfg)
    for i, s in enumerate(scs):
        single = rep.rollout_object(bunny, s.state0, s.forces, s.contacts, cfg)
        assert_close(batched[i], single, atol=1e-12, what=f"sequence {i}")  # BLAS blocking differs with B


def test_step_frames_equals_rollouts(box, sim):
    """step_frames (N independent frames) equals N one-frame rollouts, on every backend."""
    gen = rng(5)
    scs = [random_scenario(box, 1, gen) for _ in range(4)]
    cfg = SimConfig()
    out = sim.step_frames_object(box, np.stack([s.state0 for s in scs]), np.stack([s.forces[0] for s in scs]),
                          np.stack([s.contacts for s in scs]), cfg)
    for i, s in enumerate(scs):
        one = sim.rollout_object(box, s.state0, s.forces, s.contacts, cfg)[1]
        assert_states_close(out[i], one, atol=1e-14, what=f"frame {i}")
        assert_states_close(sim.step_frame_object(box, s.state0, s.forces[0], s.contacts, cfg), one, atol=1e-14)


def test_pybullet_quaternion_sign_is_continuous(box):
    """PyBullet rebuilds q from a matrix (sign may flip); the backend returns a continuous path."""
    sc = random_scenario(box, 30, rng(2))
    state0 = sc.state0.copy()
    state0[10:13] = [0.0, 9.0, 4.0]  # a fast spin passes w = 0 within the clip
    out = make_simulator("pybullet").rollout_object(box, state0, sc.forces * 0, sc.contacts, SimConfig())
    dots = (out[1:, 3:7] * out[:-1, 3:7]).sum(-1)
    assert (dots > 0).all()
    assert out[:, 6].min() < 0 < out[:, 6].max()  # the continuous path crosses w = 0


def test_one_client_per_process_and_one_body_per_object(box, cylinder, monkeypatch):
    """The client cache is checked against the pid (a forked worker must not reuse its parent's
    client) and bodies are keyed by object identity."""
    from forceopt.sim import pybullet_backend as pbb

    sim = make_simulator("pybullet")
    sc = random_scenario(box, 2, rng(0))
    sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig())
    world = pbb._world()
    uid = world.bodies[box].uid
    sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig())
    sim.rollout_object(cylinder, sc.state0, sc.forces, sc.contacts, SimConfig())
    assert pbb._world() is world and world.bodies[box].uid == uid
    assert world.bodies[cylinder].uid != uid
    monkeypatch.setattr(pbb.os, "getpid", lambda: -12345)  # as if in a forked child
    try:
        child = pbb._world()
        assert child is not world and child.cid != world.cid
        ref = sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig())
    finally:
        monkeypatch.undo()
        stale = pbb._LOCAL.world
        if stale is not world:
            pybullet.disconnect(stale.cid)
            pbb._LOCAL.world = world
    assert_states_close(ref, sim.rollout_object(box, sc.state0, sc.forces, sc.contacts, SimConfig()), atol=0.0)
