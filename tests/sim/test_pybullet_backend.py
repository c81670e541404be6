"""What only the PyBullet backend has: its quaternion-sign rule and its client/body caches (one
client per thread and process, one body per object)."""

from __future__ import annotations

import threading

import pybullet

from forceopt.sim import SimConfig, make_simulator
from forceopt.sim.scenarios import random_scenario
from tests.common import assert_states_close, rng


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


def test_one_client_per_thread():
    """Two threads never share a client (a shared one interleaved reset/apply/step sequences)."""
    from forceopt.sim import pybullet_backend as pbb

    cids = {}

    def work(name):
        cids[name] = pbb._world().cid

    threads = [threading.Thread(target=work, args=(n,)) for n in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    main = pbb._world().cid
    assert len({cids["a"], cids["b"], main}) == 3
