"""Frame Jacobians beyond the conformance suite: the exact Jacobian's structure, batched = single, and
how far the paper's finite-difference steps are from the exact Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.sim import BodyBatch, CompatConfig, SimConfig, make_simulator
from forceopt.sim.finite_diff import (
    FDSteps,
    fd_frame_jacobian,
    frame_jacobian,
)
from forceopt.sim.scenarios import random_scenario
from tests.common import assert_close, rng

# h = 1e-5 balances truncation (O(h²) ≈ 1e-10 relative) against rounding (eps·|x|/h ≈ 1e-11);
# measured relative errors are ~1e-10 for h in [1e-6, 1e-5] and grow outside that range.
SMALL = FDSteps(state=1e-5, force=1e-5, contact=1e-5)


def rel_err(approx: np.ndarray, exact: np.ndarray) -> float:
    """Normwise relative error max|approx − exact| / max|exact| (entries that are ~0 in a block
    would make an element-wise ratio meaningless)."""
    return float(np.abs(approx - exact).max() / np.abs(exact).max())


def test_jacobian_structure(box):
    """Sanity of the exact Jacobian: ∂v'/∂F_i = (substeps·dt/m) I for every contact (zero-order hold,
    the force acts on all substeps), ∂p'/∂p = I, and a unit quaternion's radial perturbation does
    nothing (renormalisation): d_state @ q-direction = 0."""
    cfg = SimConfig()
    sc = random_scenario(box, 1, rng(3))
    j = frame_jacobian(make_simulator("torch"), box, sc.state0, sc.forces[0], sc.contacts, cfg)
    t_frame = cfg.substeps * cfg.dt
    for i in range(5):
        assert_close(j.d_force[7:10, 3 * i:3 * i + 3], np.eye(3) * t_frame / box.mass, atol=1e-12)
    assert_close(j.d_state[0:3, 0:3], np.eye(3), atol=1e-12)
    assert_close(j.d_state[:, 3:7] @ sc.state0[3:7], np.zeros(13), atol=1e-12, what="radial q")


def test_batched_jacobians_equal_single(bunny):
    gen = rng(8)
    scs = [random_scenario(bunny, 1, gen) for _ in range(3)]
    rep, cfg = make_simulator("torch"), SimConfig()
    batch = rep.frame_jacobians(BodyBatch.from_objects([bunny] * 3, cfg), np.stack([s.state0 for s in scs]),
                                np.stack([s.forces[0] for s in scs]), np.stack([s.contacts for s in scs]))
    for i, s in enumerate(scs):
        one = frame_jacobian(rep, bunny, s.state0, s.forces[0], s.contacts, cfg)
        for block in ("next_state", "d_state", "d_force", "d_contact"):
            assert_close(getattr(batch, block)[i], getattr(one, block), atol=1e-12, what=block)


def test_paper_steps_distance_from_exact_gradient(bunny, record_property):
    """The paper's steps (0.01, 0.01, 0.05) against the exact Jacobian: a measurement (printed and
    recorded as test properties). Central differences are O(h²): halving h must quarter the error,
    which checks the measurement is truncation error and not a bug."""
    cfg = SimConfig()
    sc = random_scenario(bunny, 1, rng(21))
    pb = make_simulator("pybullet")
    exact = frame_jacobian(make_simulator("torch"), bunny, sc.state0, sc.forces[0], sc.contacts,
                                   cfg)
    paper = fd_frame_jacobian(pb, bunny, sc.state0, sc.forces[0], sc.contacts, cfg, FDSteps())
    half = fd_frame_jacobian(pb, bunny, sc.state0, sc.forces[0], sc.contacts, cfg,
                             FDSteps(0.005, 0.005, 0.025))
    for block in ("d_state", "d_force", "d_contact"):
        e_paper = rel_err(getattr(paper, block), getattr(exact, block))
        e_half = rel_err(getattr(half, block), getattr(exact, block))
        record_property(f"paper_h_rel_err_{block}", e_paper)
        print(f"paper steps: {block} rel. err {e_paper:.3e} (half steps {e_half:.3e})")
        if block != "d_force":  # the force dependence is nearly linear: its error is ~rounding
            assert 3.0 < e_paper / e_half < 5.0, f"{block}: not O(h²): {e_paper:.2e} vs {e_half:.2e}"
