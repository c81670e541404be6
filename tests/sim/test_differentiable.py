"""DifferentiableStep: gradcheck, exact vs central differences through a 10-frame keypoint loss
(reverse mode through time), the authors' one-sided scheme and its call count, device/dtype."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forceopt.errors import ForceoptError
from forceopt.geometry import DATASETFORCE_CAMERA, state_to_keypoints_px
from forceopt.sim import BodyBatch, DifferentiableStep, FDSteps, SimConfig
from forceopt.sim.scenarios import random_scenario
from tests.common import rng

N_FRAMES = 10
SMALL = FDSteps(state=1e-6, force=1e-6, contact=1e-6)


def _problem(objs, seed=0, n_frames=N_FRAMES):
    """Mixed bodies, initial states, forces, contacts (tensors requiring grad) and target pixels."""
    gen = rng(seed)
    scs = [random_scenario(o, n_frames, gen, force_scale=0.1) for o in objs]
    bodies = BodyBatch.from_objects(objs, SimConfig())
    s = torch.tensor(np.stack([x.state0 for x in scs]), requires_grad=True)
    f = torch.tensor(np.stack([x.forces for x in scs]), requires_grad=True)
    c = torch.tensor(np.stack([x.contacts for x in scs]), requires_grad=True)
    target = torch.tensor(gen.normal(960.0, 50.0, (len(objs), n_frames, 10, 2)))
    return bodies, s, f, c, target


def keypoint_loss(step, bodies, s, f, c, target):
    """Mean squared reprojection error (px²) of the keypoints over the frames, stepping frame by frame."""
    state, states = s, []
    for t in range(f.shape[1]):
        state = step(bodies, state, f[:, t], c)
        states.append(state)
    px = state_to_keypoints_px(torch.stack(states, dim=1), bodies.keypoints, DATASETFORCE_CAMERA)
    return ((px - target) ** 2).mean()


def _grads(step, problem):
    bodies, s, f, c, target = problem
    return torch.autograd.grad(keypoint_loss(step, bodies, s, f, c, target), (s, f, c))


def _rel(a, b) -> float:
    return float((a - b).abs().max() / b.abs().max())


def test_gradcheck_exact(box, bunny):
    bodies, s, f, c, _ = _problem([box, bunny], n_frames=1)
    step = DifferentiableStep("exact")
    assert torch.autograd.gradcheck(lambda s_, f_, c_: step(bodies, s_, f_, c_), (s, f[:, 0], c),
                                    eps=1e-6, atol=1e-7, rtol=1e-5)


@pytest.mark.parametrize("backend", ["pybullet", "torch"])
def test_exact_and_central_agree_on_a_10_frame_keypoint_loss(box, bunny, cylinder, backend):
    problem = _problem([box, bunny, cylinder])
    exact = _grads(DifferentiableStep("exact"), problem)
    central = _grads(DifferentiableStep("central", backend=backend, fd_steps=SMALL), problem)
    for name, a, b in zip(("state0", "forces", "contacts"), central, exact):
        assert float(b.abs().max()) > 0
        assert _rel(a, b) <= 1e-4, f"{name}: rel. {_rel(a, b):.2e}"


def test_paper_steps_are_further_from_exact(box, bunny):
    """At the paper's steps (0.01, 0.01, 0.05) central differences are measurably off (O(h²))."""
    problem = _problem([box, bunny])
    exact = _grads(DifferentiableStep("exact"), problem)
    paper = _grads(DifferentiableStep("central"), problem)
    small = _grads(DifferentiableStep("central", fd_steps=SMALL), problem)
    for a, p, e in zip(small, paper, exact):
        assert _rel(a, e) < _rel(p, e) < 0.2


class _Counting:
    """Wraps a backend, counting step_frames calls and their frames."""

    def __init__(self, sim):
        self.sim, self.calls, self.frames = sim, 0, 0

    def step_frames(self, bodies, states, forces, contacts):
        self.calls += 1
        self.frames += len(states)
        return self.sim.step_frames(bodies, states, forces, contacts)


@pytest.mark.parametrize("grad, per_frame", [("central", 87), ("authors", 44)])
def test_fd_call_counts_one_batched_call(box, bunny, grad, per_frame):
    """All perturbations of all B frames go to the backend in ONE call: 87 (central) or 44 (the
    authors' one-sided scheme: 1 + 13 + 30) steps per frame."""
    bodies, s, f, c, _ = _problem([box, bunny, box], n_frames=1)
    step = DifferentiableStep(grad, seed=0)
    step.sim = counting = _Counting(step.sim)
    out = step(bodies, s, f[:, 0], c)
    assert counting.calls == 1 and counting.frames == per_frame * 3
    out.sum().backward()
    assert counting.calls == 1  # the backward reuses the Jacobians


def test_authors_scheme_is_seeded_and_one_sided(box, bunny):
    problem = _problem([box, bunny], n_frames=3)
    exact = _grads(DifferentiableStep("exact"), problem)
    a1 = _grads(DifferentiableStep("authors", seed=3, fd_steps=SMALL), problem)
    a2 = _grads(DifferentiableStep("authors", generator=torch.Generator().manual_seed(3), fd_steps=SMALL), problem)
    paper = _grads(DifferentiableStep("authors", seed=3), problem)
    for x, y, e, p in zip(a1, a2, exact, paper):
        assert torch.equal(x, y)  # same seed, same signs, same gradient
        assert _rel(x, e) <= 1e-3  # one-sided: O(h)
        assert _rel(p, e) > _rel(x, e)


def test_fd_returns_on_the_inputs_dtype(box, bunny):
    bodies, s, f, c, _ = _problem([box, bunny], n_frames=1)
    s32, f32, c32 = (x.detach().float().requires_grad_() for x in (s, f[:, 0], c))
    out = DifferentiableStep("central")(bodies, s32, f32, c32)
    assert out.dtype == torch.float32
    g = torch.autograd.grad(out.sum(), (s32, f32, c32))
    assert all(x.dtype == torch.float32 for x in g)
    ref = DifferentiableStep("central")(bodies, s.detach(), f[:, 0].detach(), c.detach())
    assert float((out.detach().double() - ref).abs().max()) < 1e-5


def test_shared_contacts_get_summed_gradient(box):
    bodies, s, f, c, _ = _problem([box, box], n_frames=1)
    shared = c[0].detach().clone().requires_grad_()
    for grad in ("exact", "central"):
        step = DifferentiableStep(grad, fd_steps=SMALL)
        g_shared = torch.autograd.grad(step(bodies, s, f[:, 0], shared).sum(), shared)[0]
        per = c[0].detach().expand(2, 5, 3).clone().requires_grad_()
        g_per = torch.autograd.grad(step(bodies, s, f[:, 0], per).sum(), per)[0]
        assert g_shared.shape == (5, 3)
        assert _rel(g_shared, g_per.sum(0)) < 1e-12


def test_bad_arguments():
    with pytest.raises(ForceoptError, match="grad: unknown scheme 'forward'"):
        DifferentiableStep("forward")
    with pytest.raises(ForceoptError, match="the 'authors' scheme draws random signs"):
        DifferentiableStep("authors")
    with pytest.raises(ForceoptError, match="exact gradient is the torch backend's"):
        DifferentiableStep("exact", backend="pybullet")
