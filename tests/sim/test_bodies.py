"""BodyBatch and mixed-object batches: per-sample parameters, device/dtype, sub-batches; mixed
batches equal per-object runs and PyBullet; per-sample keypoint projection; the float32 policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forceopt.errors import ForceoptError
from forceopt.geometry import DATASETFORCE_CAMERA, state_to_keypoints_px
from forceopt.sim import BodyBatch, CompatConfig, SimConfig, make_simulator
from forceopt.sim.scenarios import random_scenario
from tests.common import assert_close, assert_states_close, rng


@pytest.fixture(scope="module")
def mixed(box, bunny, cylinder):
    """Four samples of three objects (box twice), 12 frames each."""
    objs = [box, bunny, cylinder, box]
    gen = rng(31)
    scs = [random_scenario(o, 12, gen) for o in objs]
    return (objs, np.stack([s.state0 for s in scs]), np.stack([s.forces for s in scs]),
            np.stack([s.contacts for s in scs]))


def test_from_objects_per_sample_parameters(box, bunny):
    cfg = SimConfig(compat=CompatConfig(mass_override=0.02, bullet_inertia=False, gravity_magnitude=1.0))
    b = BodyBatch.from_objects([box, bunny, box], cfg)
    assert len(b) == 3 and b.objects == (box, bunny, box)
    assert b.mass.shape == (3,) and b.inertia.shape == (3, 3, 3) and b.gravity.shape == (3, 3)
    assert b.keypoints.shape == (3, 10, 3)
    assert_close(b.mass, [0.02] * 3, atol=0)
    # compat: the inertia is scaled with the mass override, per object
    assert_close(b.inertia[1], bunny.inertia * 0.02 / bunny.mass, rtol=1e-15)
    assert_close(b.inertia[0] @ b.inertia_inv[0], np.eye(3), atol=1e-12)
    assert_close(b.keypoints[1], bunny.keypoints, atol=0)
    # |g| rescaled to 1, then rounded to float32 as the authors' env holds it
    assert_close(np.linalg.norm(b.gravity.numpy(), axis=1), [1.0] * 3, atol=1e-7)
    assert b.force_substeps == 1 and b.force_scale == 4.0 and b.damping == float(np.float32(0.04))


def test_to_and_indexing(box, bunny, cylinder):
    b = BodyBatch.from_objects([box, bunny, cylinder], SimConfig())
    f32 = b.to(dtype=torch.float32)
    assert f32.mass.dtype == f32.inertia.dtype == f32.keypoints.dtype == torch.float32
    assert b.to() is b
    for idx in (torch.tensor([2, 0]), [2, 0], np.array([False, False, True]) | np.array([True, False, False])):
        sub = b[idx]
        names = [o.name for o in sub.objects]
        assert names == (["cylinder", "box"] if len(names) == 2 and names[0] == "cylinder" else ["box", "cylinder"])
        assert_close(sub.mass, [o.mass for o in sub.objects], atol=0)
    assert len(b[1:]) == 2 and b[1:].objects == (bunny, cylinder) and len(b[0]) == 1
    assert b.repeat_interleave(2).objects == (box, box, bunny, bunny, cylinder, cylinder)
    with pytest.raises(ForceoptError, match="index out of range"):
        b[[5]]


def test_mixed_batch_equals_per_object_runs_and_pybullet(mixed):
    objs, s, f, c = mixed
    cfg = SimConfig()
    bodies = BodyBatch.from_objects(objs, cfg)
    torch_sim = make_simulator("torch")
    out = torch_sim.rollout(bodies, s, f, c).states.numpy()
    ref = make_simulator("pybullet").rollout(bodies, s, f, c).states
    for i, o in enumerate(objs):
        single = torch_sim.rollout(BodyBatch.from_objects([o], cfg), s[i:i + 1], f[i:i + 1], c[i:i + 1]).states
        # equal up to rounding: batched kernels may round differently by batch size
        # (measured on an AMD EPYC: 1.1e-14 on a 7.1, ~12 ulp; elsewhere bit for bit)
        assert_close(out[i], single[0], atol=1e-15, rtol=1e-13, what=f"{o.name} batched vs alone")
        alone_pb = make_simulator("pybullet").rollout_object(o, s[i], f[i], c[i], cfg)
        assert_close(ref[i], alone_pb, atol=0.0, what=f"{o.name} pybullet batched vs alone")
    assert_states_close(out, ref, atol=1e-9, what="mixed batch torch vs pybullet")


def test_substates(mixed):
    objs, s, f, c = mixed
    bodies = BodyBatch.from_objects(objs, SimConfig())
    rt = make_simulator("torch").rollout(bodies, s, f, c, substeps=True)
    ra = make_simulator("torch").rollout(bodies, s, f, c, substeps=True)
    rp = make_simulator("pybullet").rollout(bodies, s, f, c, substeps=True)
    assert rt.substates.shape == (4, 12, 8, 13)
    assert_close(rt.substates[:, :, 0], rt.states[:, :-1], atol=0, what="substep 0 is the frame start")
    assert_close(rt.substates, ra.substates, atol=1e-12)
    assert_states_close(rp.substates, rt.substates.numpy(), atol=1e-9, what="pybullet substates")
    assert make_simulator("torch").rollout(bodies, s, f, c).substates is None


def test_meta_device_autograd_path(mixed):
    """Constants are built on the inputs' device: a rollout on `meta` (no data) runs through."""
    objs, s, f, c = mixed
    bodies = BodyBatch.from_objects(objs, SimConfig()).to("meta")
    args = [torch.as_tensor(x).to("meta") for x in (s, f, c)]
    r = make_simulator("torch").rollout(bodies, *args, substeps=True)
    assert r.states.device.type == "meta" and r.states.shape == (4, 13, 13)
    assert r.substates.shape == (4, 12, 8, 13) and r.info.nonfinite.device.type == "meta"
    px = state_to_keypoints_px(r.states, bodies.keypoints, DATASETFORCE_CAMERA)
    assert px.shape == (4, 13, 10, 2) and px.device.type == "meta"


def test_float32_policy(mixed):
    """The torch backend computes in its inputs' dtype: float32 in, float32 out, equal to the float64
    result to float32 rounding; inputs of different dtypes are refused."""
    objs, s, f, c = mixed
    bodies = BodyBatch.from_objects(objs, SimConfig())
    ref = make_simulator("torch").rollout(bodies, s, f, c).states
    out = make_simulator("torch").rollout(bodies, *(torch.tensor(x, dtype=torch.float32) for x in (s, f, c))).states
    assert out.dtype == torch.float32
    assert_close(out.double(), ref, atol=2e-4, what="float32")
    assert float((out.double() - ref).abs().max()) > 0  # really computed in float32
    with pytest.raises(ForceoptError, match="forces: dtype/device torch.float32/cpu differs"):
        make_simulator("torch").rollout(bodies, torch.tensor(s), torch.tensor(f, dtype=torch.float32), c)
    # numpy backends: float32 in is computed in float64 (exact widening), float64 out
    p32 = make_simulator("pybullet").rollout(bodies, s.astype(np.float32), f.astype(np.float32),
                                             c.astype(np.float32)).states
    p64 = make_simulator("pybullet").rollout(bodies, s.astype(np.float32).astype(float),
                                             f.astype(np.float32).astype(float),
                                             c.astype(np.float32).astype(float)).states
    assert p32.dtype == np.float64
    assert_close(p32, p64, atol=0)


def test_per_sample_keypoint_projection(mixed):
    objs, s, f, c = mixed
    bodies = BodyBatch.from_objects(objs, SimConfig())
    states = make_simulator("torch").rollout(bodies, s, f, c).states
    px = state_to_keypoints_px(states, bodies.keypoints, DATASETFORCE_CAMERA)
    assert px.shape == (4, 13, 10, 2)
    for i, o in enumerate(objs):
        assert_close(px[i], state_to_keypoints_px(states[i].numpy(), o.keypoints, DATASETFORCE_CAMERA), atol=1e-9, rtol=1e-12)
    assert_close(state_to_keypoints_px(states.numpy(), bodies.keypoints.numpy(), DATASETFORCE_CAMERA), px, atol=1e-9, rtol=1e-12)
    with pytest.raises(ForceoptError, match="per-sample points"):
        state_to_keypoints_px(states[:3], bodies.keypoints, DATASETFORCE_CAMERA)


def test_non_unit_quaternion_refused_without_normalisation(mixed):
    objs, s, f, c = mixed
    bodies = BodyBatch.from_objects(objs, SimConfig())
    s2 = s.copy()
    s2[1, 3:7] *= 1.5
    with pytest.raises(ForceoptError, match="normalize_q0=False the quaternion must be unit, got norm 1.5"):
        make_simulator("torch").rollout(bodies, s2, f, c, normalize_q0=False)
    a = make_simulator("torch").rollout(bodies, s, f, c, normalize_q0=False).states
    b = make_simulator("torch").rollout(bodies, s2, f, c).states
    assert_close(a[1, 1:], b[1, 1:], atol=1e-12)


def test_gradients_through_numpy_paths_refused(mixed):
    objs, s, f, c = mixed
    bodies = BodyBatch.from_objects(objs, SimConfig())
    st = torch.tensor(s, requires_grad=True)
    with pytest.raises(ForceoptError, match="state0: requires grad"):
        make_simulator("pybullet").rollout(bodies, st, f, c)
    with pytest.raises(ForceoptError, match="forces: requires grad"):
        make_simulator("torch").rollout_object(objs[0], s[0], torch.tensor(f[0], requires_grad=True), c[0],
                                               SimConfig())
    # without grad a tensor is fine (and gives the numpy result)
    assert_close(make_simulator("pybullet").rollout(bodies, st.detach(), f, c).states,
                 make_simulator("pybullet").rollout(bodies, s, f, c).states, atol=0)
