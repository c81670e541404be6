"""The conformance suite: every backend (PyBullet, torch with each backward mode, CasADi) passes the
same tests — agreement with PyBullet (the reference) ≤ 1e-9 over 30 frames on four shapes, compat
mode, mixed-object batches, rest and the ±100 clamp, frame Jacobians vs central differences,
float32 inputs, threads and devices."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch

from forceopt.errors import ForceoptError
from forceopt.objects.rigid import RigidObject
from forceopt.sim import BodyBatch, CompatConfig, SimConfig, make_simulator
from forceopt.sim.finite_diff import FDSteps, fd_frame_jacobians
from forceopt.sim.scenarios import random_scenario
from tests.common import assert_close, assert_states_close, rng

N_FRAMES = 30
# h = 1e-5 balances truncation (O(h²) ≈ 1e-10 relative) against rounding (eps·|x|/h ≈ 1e-11).
SMALL = FDSteps(state=1e-5, force=1e-5, contact=1e-5)
BACKENDS = {
    "pybullet": lambda: make_simulator("pybullet"),
    "torch": lambda: make_simulator("torch"),
    "casadi": lambda: make_simulator("casadi"),
}
DAMPING_ONLY = CompatConfig(impulse=False, mass_override=None, gravity=None, force_multiplier=1.0, float32=False,
                            snap_to_vertices=False, bullet_inertia=False)


@pytest.fixture(scope="module", params=list(BACKENDS))
def backend(request):
    return BACKENDS[request.param]()


@pytest.fixture(scope="module")
def reference():
    return make_simulator("pybullet")


@pytest.fixture(scope="session")
def asymmetric_box():
    return RigidObject.box("asym", [0.05, 0.1, 0.2], 0.5)  # three distinct principal moments


@pytest.fixture(scope="session", params=["box", "cylinder", "bunny", "asymmetric_box"])
def shape(request):
    return request.getfixturevalue(request.param)


def _np(x) -> np.ndarray:
    return x.detach().cpu().double().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, float)


def _batch(objs, n_frames, seed, force_scale=0.3):
    gen = rng(seed)
    scs = [random_scenario(o, n_frames, gen, force_scale=force_scale) for o in objs]
    return (np.stack([s.state0 for s in scs]), np.stack([s.forces for s in scs]),
            np.stack([s.contacts for s in scs]))


def _rollout(sim, objs, cfg, s, f, c, **kw):
    return sim.rollout(BodyBatch.from_objects(objs, cfg), s, f, c, **kw)


# ------------------------------------------------------------------ agreement with the reference
@pytest.mark.parametrize("force_frame", ["world", "body"])
def test_agrees_with_pybullet_over_30_frames(backend, reference, shape, force_frame):
    cfg = SimConfig(force_frame=force_frame)
    s, f, c = _batch([shape] * 2, N_FRAMES, 0)
    ref = _rollout(reference, [shape] * 2, cfg, s, f, c).states
    out = _np(_rollout(backend, [shape] * 2, cfg, s, f, c).states)
    assert out.shape == (2, N_FRAMES + 1, 13)
    assert np.abs(ref[:, -1, :3] - ref[:, 0, :3]).max() > 0.05  # the motion is not trivial
    assert_states_close(out, ref, atol=1e-9, what=f"{backend.name} {shape.name}")


def test_spin_near_the_intermediate_axis(backend, reference, bunny):
    """The bunny (inertia not diagonal in its frame) spun about its intermediate principal axis —
    the unstable one, where integrator differences grow fastest."""
    cfg = SimConfig(gravity=(0.0, 0.0, 0.0))
    s, f, c = _batch([bunny], N_FRAMES, 5)
    moments, axes = np.linalg.eigh(bunny.inertia)
    rot = torch.tensor(s[0, 3:7])  # ω = R A [ε, 8, ε] (intermediate moment is the middle eigenvalue)
    from forceopt.geometry.rotations import unitquat_to_rotmat

    s[0, 10:13] = unitquat_to_rotmat(rot.numpy()) @ axes @ np.array([0.02, 8.0, 0.02])
    f[:] = 0.0
    ref = _rollout(reference, [bunny], cfg, s, f, c).states
    out = _np(_rollout(backend, [bunny], cfg, s, f, c).states)
    assert_states_close(out, ref, atol=1e-9, what=f"{backend.name} intermediate-axis spin")


@pytest.mark.parametrize("compat", [CompatConfig(), DAMPING_ONLY], ids=["authors", "damping_only"])
def test_compat_agrees_with_pybullet(backend, reference, box, bunny, compat):
    """Compat mode (impulse, mass override, |g| = 1, ×4 forces, Bullet's damping law). Forces are
    scaled down by the multiplier and the mass ratio so the motion stays hand-like."""
    cfg = SimConfig(compat=compat)
    objs = [box, bunny]
    s, f, c = _batch(objs, N_FRAMES, 7, force_scale=1.0)
    if compat.mass_override:
        f = f * np.array([0.25 * compat.mass_override / o.mass for o in objs])[:, None, None, None]
    ref = _rollout(reference, objs, cfg, s, f, c).states
    out = _np(_rollout(backend, objs, cfg, s, f, c).states)
    assert_states_close(out, ref, atol=1e-9, what=f"{backend.name} compat")


def test_mixed_batch_equals_per_object_runs(backend, box, bunny, cylinder):
    objs = [bunny, box, cylinder, bunny]
    cfg = SimConfig()
    s, f, c = _batch(objs, 8, 11)
    mixed = _np(_rollout(backend, objs, cfg, s, f, c).states)
    for i, o in enumerate(objs):
        alone = _np(_rollout(backend, [o], cfg, s[i:i + 1], f[i:i + 1], c[i:i + 1]).states)[0]
        # equal up to rounding: batched kernels may round differently by batch size (measured on an
        # AMD EPYC: 1.0e-14 on a 1.25, ~45 ulp)
        assert_close(mixed[i], alone, atol=1e-15, rtol=1e-13, what=f"{backend.name} sample {i}")


def test_step_frames_equal_one_frame_rollouts(backend, box, cylinder):
    objs = [box, cylinder, box]
    cfg = SimConfig()
    s, f, c = _batch(objs, 1, 5)
    bodies = BodyBatch.from_objects(objs, cfg)
    out = _np(backend.step_frames(bodies, s, f[:, 0], c))
    one = _np(backend.rollout(bodies, s, f, c).states)[:, 1]
    assert_states_close(out, one, atol=1e-14)


# ------------------------------------------------------------------ rest and the clamp
def test_rest_and_the_clamp_are_finite_and_agree(backend, reference, box):
    """ω = 0 (a body at rest under gravity) and |v|, |ω| beyond btMultiBody's ±100: states equal
    PyBullet's, the clamp acts (and is reported), and the frame Jacobians are finite."""
    cfg = SimConfig()
    s, f, c = _batch([box, box], 3, 3)
    s[0, 7:13] = 0.0  # at rest
    f[0] = 0.0
    s[1, 7:10] = [150.0, -120.0, 20.0]  # a reader's noisy |ω| > 100 initial state
    s[1, 10:13] = [0.0, 0.0, 130.0]
    ref = _rollout(reference, [box, box], cfg, s, f, c).states
    # substeps=True: PyBullet reports clamp hits at the states it reads (every substep start then)
    roll = _rollout(backend, [box, box], cfg, s, f, c, substeps=True)
    out = _np(roll.states)
    assert np.isfinite(out).all()
    assert np.abs(ref[1, 1:, 7:13]).max() <= 100.0 and ref[1, 1, 7] > 99.0 and ref[1, 1, 8] < -99.0  # clamped
    assert_states_close(out, ref, atol=1e-9, what=f"{backend.name} rest/clamp")
    hits, nonfinite = _np(roll.info.clamp_hits), _np(roll.info.nonfinite)
    assert hits[0] == 0 and hits[1] > 0 and not nonfinite.any()
    jac = backend.frame_jacobians(BodyBatch.from_objects([box, box], cfg), s, f[:, 0], c)
    for block in ("d_state", "d_force", "d_contact"):
        assert np.isfinite(getattr(jac, block)).all(), f"{backend.name} {block} not finite"
    # clamped components carry no derivative w.r.t. the state they came from
    assert_close(jac.d_state[1, 7, 7], 0.0, atol=0, what="d v_x' / d v_x at the clamp")


# ------------------------------------------------------------------ derivatives
# The smooth compat conventions; float32 rounding and vertex snapping are not differentiable (their
# derivatives are straight-through and zero by design) and would only add FD noise here.
SMOOTH_COMPAT = CompatConfig(float32=False, snap_to_vertices=False)


@pytest.mark.parametrize("compat, force_frame", [(None, "world"), (SMOOTH_COMPAT, "world"), (None, "body")],
                         ids=["si", "compat", "body"])
def test_frame_jacobians_match_central_differences(backend, reference, any_object, compat, force_frame):
    """Every backend's own frame Jacobians (exact for torch and CasADi; PyBullet's are central
    differences) against PyBullet's central differences at h = 1e-5."""
    cfg = SimConfig(compat=compat, force_frame=force_frame)
    s, f, c = _batch([any_object] * 2, 1, 21, force_scale=0.1 if compat else 1.0)
    bodies = BodyBatch.from_objects([any_object] * 2, cfg)
    _assert_jacobians_match(backend, reference, bodies, s, f, c, any_object.name)


def _assert_jacobians_match(backend, reference, bodies, s, f, c, what):
    """The backend's frame Jacobians of the first frame against PyBullet's central differences."""
    fd = fd_frame_jacobians(reference, bodies, s, f[:, 0], c, SMALL)
    kw = {"steps": SMALL} if backend.name == "pybullet" else {}
    jac = backend.frame_jacobians(bodies, s, f[:, 0], c, **kw)
    assert_close(jac.next_state, fd.next_state, atol=1e-12, what="next state")
    for block in ("d_state", "d_force", "d_contact"):
        a, e = getattr(jac, block), getattr(fd, block)
        assert a.shape == e.shape == (len(s), 13, 13 if block == "d_state" else 15)
        err = float(np.abs(a - e).max() / np.abs(e).max())
        assert err <= 1e-6, f"{backend.name} {what} {block}: rel. err {err:.2e}"


# ------------------------------------------------------------------ simulation rates
# ω = (90, -70, 60): |ω|·dt = 2.1, 1.07, 0.54 at 60, 120, 240 Hz, so Bullet's π/4 angular-motion limit
# (|ω| set to π/(4·dt) in the quaternion update) acts at 60 and 120 Hz and not at 240 Hz.
FAST_SPIN = np.array([90.0, -70.0, 60.0])


@pytest.mark.parametrize("sim_hz", [60, 120, 240])
def test_agrees_with_pybullet_at_60_120_240_hz(backend, reference, asymmetric_box, bunny, sim_hz):
    """Each rate PyBullet may run at, ordinary motion over 30 frames and a fast spin over 10 (the
    spin's rounding grows ~2.5× a frame under the clamp: 1e-14 after one frame, ≤ 2e-11 after 10)."""
    cfg = SimConfig(fps=30, sim_hz=sim_hz)
    objs = [asymmetric_box, bunny]
    s, f, c = _batch(objs, N_FRAMES, 13)
    ref = _rollout(reference, objs, cfg, s, f, c).states
    out = _np(_rollout(backend, objs, cfg, s, f, c).states)
    assert_states_close(out, ref, atol=1e-9, what=f"{backend.name} at {sim_hz} Hz")
    s[:, 10:13] = FAST_SPIN
    ref = _rollout(reference, objs, cfg, s, f[:, :10], c).states
    out = _np(_rollout(backend, objs, cfg, s, f[:, :10], c).states)
    acted = (np.linalg.norm(ref[:, :-1, 10:13], axis=-1) / sim_hz > np.pi / 4).any()
    assert acted == (sim_hz < 240), "the spin must reach the limit at 60 and 120 Hz only"
    assert_states_close(out, ref, atol=1e-9, what=f"{backend.name} fast spin at {sim_hz} Hz")


def test_frame_jacobians_past_the_angular_limit(backend, reference, asymmetric_box):
    """Past the limit the quaternion update's half angle is constant (π/8): every backend's frame
    Jacobians at 60 Hz match PyBullet's central differences, as below it."""
    cfg = SimConfig(fps=30, sim_hz=60)
    s, f, c = _batch([asymmetric_box] * 2, 1, 17)
    s[:, 10:13] = FAST_SPIN
    s[1, 10:13] *= 0.3  # |ω|·dt = 0.64, below the limit
    bodies = BodyBatch.from_objects([asymmetric_box] * 2, cfg)
    _assert_jacobians_match(backend, reference, bodies, s, f, c, "at 60 Hz past the limit")


# ------------------------------------------------------------------ inputs, threads, devices
def test_float32_inputs(backend, box, bunny):
    """float32 in: numpy backends widen exactly and compute in float64; the torch backend computes
    in float32 (close to float64, not equal)."""
    objs, cfg = [box, bunny], SimConfig()
    s, f, c = (x.astype(np.float32) for x in _batch(objs, 10, 2))
    out = _rollout(backend, objs, cfg, s, f, c).states
    ref = _np(_rollout(backend, objs, cfg, *(x.astype(float) for x in (s, f, c))).states)
    if backend.name == "torch":
        out32 = _rollout(backend, objs, cfg, *(torch.from_numpy(x) for x in (s, f, c))).states
        assert out32.dtype == torch.float32
        assert_close(_np(out32), ref, atol=2e-4, what="float32 torch")
    else:
        assert out.dtype == np.float64
        assert_close(out, ref, atol=0, what=f"{backend.name} float32 widened")


def test_threads_equal_serial(backend, box, bunny):
    """Rollouts from several threads at once equal the serial results (a client per thread)."""
    objs, cfg = [box, bunny], SimConfig()
    inputs = [_batch(objs, 6, seed) for seed in range(12)]
    serial = [_np(_rollout(backend, objs, cfg, *x).states) for x in inputs]
    results: dict[int, np.ndarray] = {}
    errors: list[BaseException] = []

    def work(ids):
        try:
            for _ in range(3):
                for i in ids:
                    out = _np(_rollout(backend, objs, cfg, *inputs[i]).states)
                    if i in results and not np.array_equal(results[i], out):
                        raise AssertionError(f"input {i}: repeat differs")
                    results[i] = out
        except BaseException as e:  # reported in the main thread
            errors.append(e)

    threads = [threading.Thread(target=work, args=(list(range(k, 12, 4)),)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[0]
    for i in range(12):
        assert_close(results[i], serial[i], atol=0, what=f"{backend.name} threaded input {i}")


DEVICES = ["meta"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("device", DEVICES)
def test_device(backend, box, bunny, device):
    """The torch backend runs on the inputs' device (``meta`` here checks that every constant is
    built there; CUDA where present); the numpy backends take CPU tensors without grad and refuse
    a gradient they would drop."""
    objs, cfg = [box, bunny], SimConfig()
    s, f, c = _batch(objs, 4, 9)
    bodies = BodyBatch.from_objects(objs, cfg)
    if backend.name != "torch":
        tensors = [torch.from_numpy(x) for x in (s, f, c)]
        assert_close(backend.rollout(bodies, *tensors).states, backend.rollout(bodies, s, f, c).states, atol=0)
        with pytest.raises(ForceoptError, match="forces: requires grad"):
            backend.rollout(bodies, s, tensors[1].clone().requires_grad_(), c)
        return
    args = [torch.from_numpy(x).to(device) for x in (s, f, c)]
    roll = backend.rollout(bodies.to(device), *args, substeps=True)
    assert roll.states.device.type == device and roll.states.shape == (2, 5, 13)
    assert roll.substates.device.type == device and roll.info.clamp_hits.device.type in (device, "cpu")
    if device != "meta":
        assert_states_close(_np(roll.states), make_simulator("pybullet").rollout(bodies, s, f, c).states,
                            atol=1e-9)


def test_quaternion_sign_past_pi_per_frame(backend, reference, box):
    """A frame turning the body by more than π: PyBullet's output keeps ⟨q_t, q_{t−1}⟩ ≥ 0; the
    replicas integrate a continuous path whose sign then differs — equal up to sign (the
    documented rule)."""
    cfg = SimConfig(gravity=(0.0, 0.0, 0.0))
    s, f, c = _batch([box], 6, 4)
    s[0, 10:13] = [0.0, 0.0, 99.0]  # 3.3 rad per frame
    f[:] = 0.0
    ref = _rollout(reference, [box], cfg, s, f, c).states[0]
    out = _np(_rollout(backend, [box], cfg, s, f, c).states)[0]
    assert ((ref[1:, 3:7] * ref[:-1, 3:7]).sum(-1) >= 0).all()
    assert_states_close(out, ref, atol=1e-9)
    if backend.name != "pybullet":
        assert ((out[1:, 3:7] * out[:-1, 3:7]).sum(-1) < 0).any()
