"""The torch wrench split: the SOCP of forceopt.wrench, in the cones, differentiable; the default
force head built on it starts as the static-hold baseline."""

from __future__ import annotations

import numpy as np
import torch

from forceopt.wrench import contact_forces_to_wrench, distribute_wrench, friction_cone_margin
from learn import baselines as bl
from learn.config import preset
from learn.model import ForceModel, static_hold_wrench
from learn.simulate import SimLayer
from learn.split import RHO, split_wrench

MU = 0.8


def _grasps(n, seed, spread=0.5, load=0.5):
    """n five-finger grasps on a sphere of radius 5 cm (a band of height ±spread·r) and wrenches of a
    0.3 kg object: gravity plus a random disturbance of ``load`` N and load/100 N·m."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, (n, 5))
    z = rng.uniform(-spread, spread, (n, 5))
    unit = np.stack([np.sqrt(1 - z ** 2) * np.cos(th), np.sqrt(1 - z ** 2) * np.sin(th), z], -1)
    w = np.zeros((n, 6))
    w[:, 2] = 0.3 * 9.81
    w[:, :3] += rng.normal(0, load, (n, 3))
    w[:, 3:] = rng.normal(0, load / 100, (n, 3))
    return w, 0.05 * unit, -unit


def _split(w, pts, nrm):
    n = len(w)
    return split_wrench(torch.tensor(w), torch.tensor(pts), torch.tensor(nrm), MU,
                        torch.full((n,), 0.3 * 9.81, dtype=torch.float64),
                        torch.full((n,), 0.05, dtype=torch.float64)).forces


def test_the_split_solves_the_socp_of_forceopt_wrench():
    weight = 0.3 * 9.81
    for w, pts, nrm in (_grasps(24, 0), _grasps(32, 1, spread=0.9, load=5.0)):
        ref = distribute_wrench(w, pts, nrm, mu=MU)
        f = _split(w, pts, nrm).numpy()
        # a hand's grasp: reproducible, no finger above 3 object weights. Beyond that the penalty trades
        # the last per-mille of the wrench against the squeeze (module docstring)
        hand = ref.exact & (np.linalg.norm(ref.forces, axis=-1).max(-1) <= 3 * weight)
        assert hand.sum() >= 0.6 * len(w)
        # the penalty's bias: a wrench is reproduced to ‖y‖/ρ (module docstring), y the dual ~ the forces'
        # size in units of m·|g| (≤ 3 here) times the lever arms' inverse (≤ 1/r): ≲ 30/ρ
        bias = 30 / RHO
        resid = np.abs(contact_forces_to_wrench(f, pts) - w).max(-1) / weight
        assert (resid[hand] < bias).all(), resid[hand]
        err = np.abs(f - ref.forces).max(axis=(1, 2)) / weight
        # CLARABEL's own tolerance (1e-8 relative) is far below; the split's bias moves the forces ≲ the
        # residual, more where the optimum is flat (a finger at its friction limit)
        assert np.median(err[hand]) < bias and err[hand].max() < 100 * bias, err[hand]


def test_every_finger_pushes_inside_its_cone_even_where_no_split_reproduces_the_wrench():
    w, pts, nrm = _grasps(32, 1, spread=0.9, load=5.0)  # large loads: many infeasible
    f = _split(w, pts, nrm).numpy()
    assert np.isfinite(f).all()
    # on the cone's boundary where friction is at its limit, to rounding of the forces' size
    scale = 1e-12 * np.abs(f).max()
    assert (friction_cone_margin(f, nrm, MU) >= -scale).all()
    assert ((f * nrm).sum(-1) >= -scale).all()
    assert not distribute_wrench(w, pts, nrm, mu=MU).exact.all()


def test_the_split_is_differentiable():
    w, pts, nrm = _grasps(3, 2, load=0.3)
    W, P, N = (torch.tensor(a, requires_grad=True) for a in (w, pts, nrm))
    fs, ls = torch.full((3,), 0.3 * 9.81, dtype=torch.float64), torch.full((3,), 0.05, dtype=torch.float64)

    def f(W, P, N):
        return split_wrench(W, P, N / N.norm(dim=-1, keepdim=True), MU, fs, ls).forces

    # FD of a Newton solve converged to rounding: eps 1e-6 N, m leaves ~1e-8 relative; atol in N
    assert torch.autograd.gradcheck(f, (W, P, N), eps=1e-6, atol=1e-5, rtol=1e-3)


def test_at_initialisation_the_default_head_is_the_static_hold(train_ds, train_table, mixed_batch):
    cfg = preset("tiny", "gt-cp")
    assert cfg.model.force_head == "wrench"
    torch.manual_seed(0)
    model = ForceModel(cfg.model, 512, 49)
    sim = SimLayer(cfg.sim, train_ds.objects, train_ds.reader.config.sim)
    for training in (True, False):
        model.train(training)
        pred = model(mixed_batch, train_table[mixed_batch.frame_index].float(), sim)
        forces, states, ok = bl.static_hold(mixed_batch, train_ds.objects, sim)
        assert ok.all() and pred.ok.all()
        # the same code on the same inputs: equal bit for bit
        assert torch.equal(pred.forces.detach(), forces) and torch.equal(pred.states.detach(), states)
        assert torch.equal(pred.wrenches.detach(), static_hold_wrench(sim, mixed_batch.object_index)[:, None]
                           .expand(-1, forces.shape[1], -1))


def test_the_static_hold_baseline_still_holds_the_objects(train_ds, mixed_batch):
    """The torch split in the baseline: its forces cancel gravity at every simulated pose."""
    sim = SimLayer(preset("tiny", "gt-cp").sim, train_ds.objects, train_ds.reader.config.sim)
    forces = bl.static_hold(mixed_batch, train_ds.objects, sim)[0]
    o = mixed_batch.object_index
    weight = sim.weight[o][:, None]
    net = forces.sum(-2)
    hold = static_hold_wrench(sim, o)[:, None, :3]
    assert ((net - hold).norm(dim=-1) / weight).max() < 30 / RHO


def test_a_warm_start_from_a_nearby_problem_finds_the_same_split():
    w, pts, nrm = _grasps(16, 3)
    fs, ls = torch.full((16,), 0.3 * 9.81, dtype=torch.float64), torch.full((16,), 0.05, dtype=torch.float64)
    W, P, N = (torch.tensor(a) for a in (w, pts, nrm))
    first = split_wrench(W, P, N, MU, fs, ls)
    c, s = np.cos(0.02), np.sin(0.02)  # the next frame: the object turned by 0.02 rad, the wrench moved
    R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    W2 = W + 0.02 * torch.from_numpy(np.random.default_rng(4).normal(size=(16, 6)))
    cold = split_wrench(W2, P @ R.T, N @ R.T, MU, fs, ls)
    warm = split_wrench(W2, P @ R.T, N @ R.T, MU, fs, ls, warm=first.dual)
    # both converged to the dual's tolerance (1e-13 of 1 + |y|, y ~ 1e1): forces to ~1e-10 of m·|g|
    assert torch.allclose(warm.forces, cold.forces, atol=1e-9 * 0.3 * 9.81, rtol=0)


def _split_soft(w, pts, nrm, slack):
    n = len(w)
    return split_wrench(torch.tensor(w), torch.tensor(pts), torch.tensor(nrm), MU,
                        torch.full((n,), 0.3 * 9.81, dtype=torch.float64),
                        torch.full((n,), 0.05, dtype=torch.float64), slack=slack).forces.numpy()


def test_soft_cones_reproduce_a_wrench_the_hard_cones_cannot():
    w, pts, nrm = _grasps(32, 1, spread=0.9, load=5.0)
    # half of them with every finger on one side (x > 0), asked to push the object towards +x: only
    # pulling fingers could
    rng = np.random.default_rng(7)
    th, z = rng.uniform(-0.6, 0.6, (16, 5)), rng.uniform(-0.5, 0.5, (16, 5))
    unit = np.stack([np.sqrt(1 - z ** 2) * np.cos(th), np.sqrt(1 - z ** 2) * np.sin(th), z], -1)
    pts[:16], nrm[:16] = 0.05 * unit, -unit
    w[:16, 0] = 2.0
    weight = 0.3 * 9.81
    hard = distribute_wrench(w, pts, nrm, mu=MU).exact
    assert (~hard).sum() >= 8
    f = _split_soft(w, pts, nrm, 0.05)
    resid = np.abs(contact_forces_to_wrench(f, pts) - w).max(-1) / weight
    # the dual y grows as 1/s where the cones cannot exert the wrench: the penalty's bias ‖y‖/ρ with it
    assert (resid < 30 / RHO / 0.05).all(), resid
    assert (friction_cone_margin(f[~hard], nrm[~hard], MU) < -1e-3 * weight).any(-1).all()
    # where the hard split exists it is a candidate of the soft problem (min ½‖x‖² + κ/2·d², κ = 1/s − 1):
    # κ/2·Σd² ≤ ½‖x_hard‖², d the distance outside a cone, −margin/√(1+μ²) where it is positive
    f_hard = _split(w, pts, nrm).numpy()
    d = np.clip(-friction_cone_margin(f, nrm, MU), 0, None) / np.sqrt(1 + MU ** 2)
    kappa = 1 / 0.05 - 1
    lhs = 0.5 * (f ** 2).sum((1, 2)) + 0.5 * kappa * (d ** 2).sum(-1)
    assert (lhs[hard] <= 0.5 * (f_hard ** 2).sum((1, 2))[hard] * (1 + 1e-9)).all()


def test_without_cones_the_split_is_the_minimum_norm_solution():
    w, pts, nrm = _grasps(8, 5, load=2.0)
    f = _split_soft(w, pts, nrm, 1.0)
    for i in range(len(w)):
        skew = [np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]]) for x, y, z in pts[i]]  # r × f = [r]× f
        A = np.concatenate([np.tile(np.eye(3), (1, 5)), np.concatenate(skew, 1)])
        ref = np.linalg.lstsq(A, w[i], rcond=None)[0].reshape(5, 3)  # min-norm: A has full row rank
        # the penalty's bias (≲ 30/ρ of m·|g|, as above) separates it from the exact pseudo-inverse
        np.testing.assert_allclose(f[i], ref, atol=30 / RHO * 0.3 * 9.81, rtol=0)


def test_a_small_slack_approaches_the_hard_cones():
    w, pts, nrm = _grasps(16, 0)
    exact = distribute_wrench(w, pts, nrm, mu=MU).exact
    assert exact.sum() >= 12
    hard = _split(w, pts, nrm).numpy()[exact]
    gaps = [np.abs(_split_soft(w, pts, nrm, s)[exact] - hard).max() / np.abs(hard).max() for s in (1e-2, 1e-4, 1e-6)]
    # where the cones can exert the wrench the soft optimum leaves them by O(s · the cone multipliers)
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-3, gaps


def test_the_soft_split_is_differentiable():
    w, pts, nrm = _grasps(3, 1, spread=0.9, load=5.0)
    W, P, N = (torch.tensor(a, requires_grad=True) for a in (w, pts, nrm))
    fs, ls = torch.full((3,), 0.3 * 9.81, dtype=torch.float64), torch.full((3,), 0.05, dtype=torch.float64)

    def f(W, P, N):
        return split_wrench(W, P, N / N.norm(dim=-1, keepdim=True), MU, fs, ls, slack=0.1).forces

    # large loads put forces near their cone's boundary: a smaller step than above keeps FD off the kink
    assert torch.autograd.gradcheck(f, (W, P, N), eps=1e-7, atol=1e-5, rtol=1e-3)
