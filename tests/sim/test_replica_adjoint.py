"""The hand-written backward of the replica rollout: gradcheck, and equality with plain autograd
through every op (SI, compat with damping + impulse, the ±100 clamp and Bullet's small-angle branch)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forceopt.sim import CompatConfig, SimConfig
from forceopt.sim import make_simulator
from forceopt.sim.scenarios import random_scenario
from tests.common import assert_close, rng
from tests.sim.conftest import roll


def _batch(obj, n_frames, seed, b=3, force_scale=1.0):
    gen = rng(seed)
    scs = [random_scenario(obj, n_frames, gen, force_scale=force_scale) for _ in range(b)]
    s = torch.tensor(np.stack([x.state0 for x in scs]), requires_grad=True)
    f = torch.tensor(np.stack([x.forces for x in scs]), requires_grad=True)
    c = torch.tensor(np.stack([x.contacts for x in scs]), requires_grad=True)
    return s, f, c


def test_gradcheck(bunny):
    s, f, c = _batch(bunny, 2, 0, b=2)
    rep = make_simulator("torch", backward="adjoint")
    cfg = SimConfig(compat=CompatConfig(impulse=True, mass_override=None, gravity=None, force_multiplier=1.0,
                                        damping=0.04, float32=False, snap_to_vertices=False,
                                        bullet_inertia=False))
    assert torch.autograd.gradcheck(lambda s_, f_, c_: roll(rep, bunny, s_, f_, c_, cfg),
                                    (s, f, c), eps=1e-6, atol=1e-7, rtol=1e-5)


CASES = {
    "si": (SimConfig(), 1.0, None),
    # the smooth conventions (float32 lever arms run the autograd path; snapping has no contact gradient)
    "compat": (SimConfig(compat=CompatConfig(float32=False, snap_to_vertices=False)), 0.01, None),
    "clamp": (SimConfig(), 1.0, "clamp"),
    "small_angle": (SimConfig(), 1e-6, "still"),
    # |ω|·dt = 2.1 > π/4 at 60 Hz: Bullet's angular-motion limit, a constant half angle
    "angular_limit": (SimConfig(fps=30, sim_hz=60), 1.0, "spin"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_adjoint_equals_autograd(any_object, case):
    cfg, force_scale, special = CASES[case]
    s, f, c = _batch(any_object, 4, 1, force_scale=force_scale)
    with torch.no_grad():
        if special == "clamp":
            s[0, 7] = 120.0  # v_x beyond btMultiBody's ±100: clamped, zero gradient
            s[1, 12] = -99.9  # ω_z just inside
        if special == "still":
            s[:, 10:13] *= 1e-5  # |ω| < 0.001: Bullet's Taylor branch of the quaternion update
        if special == "spin":
            s[:, 10:13] = torch.tensor([90.0, -70.0, 60.0])
    weights = torch.tensor(rng(2).standard_normal((3, 5, 13)))
    grads = {}
    for mode in ("adjoint", "autograd"):
        out = roll(make_simulator("torch", backward=mode), any_object, s, f, c, cfg)
        grads[mode] = (out.detach(), *torch.autograd.grad((out * weights).sum(), (s, f, c)))
    names = ("states", "d_state0", "d_forces", "d_contacts")
    for name, a, b in zip(names, grads["adjoint"], grads["autograd"]):
        scale = float(b.abs().max())
        assert_close(a, b, atol=1e-10 * max(scale, 1.0), what=f"{case} {name}")
