"""Physics benchmark: PyBullet rollouts and finite-difference Jacobians vs the torch replica.

Prints (through ``forceopt bench physics --json``) one JSON object; times are medians of
``repeats`` runs of this process's CPU time on ONE core (``torch.set_num_threads(1)``; PyBullet is
single-threaded); the wall-clock medians are reported beside them. Other processes share the
machine, so compare ratios taken within one run rather than absolute numbers.

Keys:
  pybullet_rollout_us           one frame (reset + 8 substeps with 5 forces + read back), amortised
                                over the 87 rollouts of one ``step_frames`` call
  pybullet_step_frame_call_us   one public ``step_frame`` call (validation included)
  fd_jacobian_ms                one frame's central-difference Jacobian, all 43 inputs, PyBullet
  raw_rollouts_ms               the same 87 rollouts as bare pybullet calls with constant arguments
                                (a textbook rollout: per substep pose read, net force, torque, step),
                                nothing else — what batched FD must beat
  raw_rollouts_5forces_ms       87 rollouts of the naive sequence (5 applyExternalForce per substep)
  replica_fwd_bwd_ms_per_clip_b1 / _b64   10-frame clip, forward + backward (autograd), per clip
  fd_pybullet_ms_per_clip       10 frames of PyBullet FD Jacobians
  replica_speedup_vs_fd_per_clip
  max_abs_state_diff_vs_pybullet   30-frame random rollouts (box, bunny), quaternions up to sign
  grad_max_rel_err_vs_fd        replica autograd vs PyBullet central differences (h = 1e-5)
  paper_h_rel_err               the paper's steps (0.01/0.01/0.05) vs the exact Jacobian, per block
  fd_jacobians_ms_per_frame     central-difference Jacobians of N = 640 frames (bunny) in ONE batched
                                PyBullet call (87·640 one-frame steps), per frame
  fd_batched_over_raw           that per-frame time over the bare 87-rollout loop (raw_rollouts_ms;
                                the target, <= 1.0)
  raw_rollouts_ms_beside_fd_batch  the bare loop timed again, 64 frames, in turn with the batched call
                                (it reads slower there, ~3.5 -> ~4.2 ms: the target uses the faster
                                raw_rollouts_ms)
  fd_batched_over_raw_beside    fd_jacobians_ms_per_frame over raw_rollouts_ms_beside_fd_batch
  fd_batched_over_single        fd_jacobians_ms_per_frame over one frame's fd_jacobian_ms (what
                                batching saves)
  exact_vjp_ms_per_frame_b64    torch backend, a 10-frame clip forward + backward at B = 64
                                mixed objects (box, bunny alternating), per sample-frame
  mixed_batch_overhead          the same clip: mixed-object batch of 64 over a single-object (bunny) batch
  casadi_frame_jacobian_us      one frame and its exact Jacobians through the CasADi frame model
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from contextlib import contextmanager

import numpy as np
import pybullet
import pybullet_data
import torch

from forceopt.objects.rigid import RigidObject
from forceopt.sim import BodyBatch, SimConfig, make_simulator
from forceopt.sim.finite_diff import FDSteps, FrameJacobian, fd_frame_jacobian, fd_frame_jacobians
from forceopt.sim.scenarios import random_scenario

N_FD_ROLLOUTS = 1 + 2 * (13 + 15 + 15)
CLIP_FRAMES = 10
FD_BATCH_FRAMES = 640
RAW_BESIDE_FRAMES = 64  # bare-loop frames timed in turn with the batched call (~10 % of its time)
CASADI_CALLS = 200  # linearise calls per timed run (one call is ~tens of µs)


def _median_s(fn, repeats: int) -> float:
    return _interleaved_medians_s([fn], repeats)[0]


def _interleaved_medians_s(fns, repeats: int, wall: dict | None = None, names=()) -> list[float]:
    """Median CPU seconds of this process for each function, run in turn within every repeat.

    CPU time, not wall time: everything timed is single-threaded (torch threads = 1, PyBullet), so
    it is the one-core cost, and other processes on a shared machine inflate it far less than the
    wall clock. Interleaving makes load changes hit all functions alike. If ``wall`` is given, the
    wall-clock medians are stored there under ``names``."""
    for fn in fns:
        fn()  # warm-up (body creation, allocator)
    cpu = [[] for _ in fns]
    clock = [[] for _ in fns]
    for _ in range(repeats):
        for fn, c, w in zip(fns, cpu, clock):
            t0, w0 = time.process_time(), time.perf_counter()
            fn()
            c.append(time.process_time() - t0)
            w.append(time.perf_counter() - w0)
    if wall is not None:
        wall.update({name: statistics.median(w) for name, w in zip(names, clock)})
    return [statistics.median(c) for c in cpu]


def bench_objects() -> tuple[RigidObject, RigidObject]:
    """A box (diagonal inertia) and the pybullet_data bunny (full inertia), hand-sized."""
    box = RigidObject.box("bench_box", [0.12, 0.06, 0.2], 0.45)
    bunny = RigidObject.from_file("bench_bunny", os.path.join(pybullet_data.getDataPath(), "bunny.obj"),
                                  0.3, scale=0.05)
    return box, bunny


@contextmanager
def _raw_rollouts(n: int, five_forces: bool):
    """A function running ``n`` one-frame rollouts as bare pybullet calls with constant arguments
    (in a client of its own, disconnected on exit)."""
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        uid = pybullet.createMultiBody(baseMass=0.3, baseCollisionShapeIndex=-1, physicsClientId=cid)
        pybullet.changeDynamics(uid, -1, localInertiaDiagonal=[1e-3, 2e-3, 3e-3], linearDamping=0,
                                angularDamping=0, physicsClientId=cid)
        get_pose, get_vel = pybullet.getBasePositionAndOrientation, pybullet.getBaseVelocity
        apply_f, apply_t = pybullet.applyExternalForce, pybullet.applyExternalTorque
        step, wf = pybullet.stepSimulation, pybullet.WORLD_FRAME
        reset_pose, reset_vel = pybullet.resetBasePositionAndOrientation, pybullet.resetBaseVelocity
        pos, quat, lin, ang = [0.0, 0.0, 0.6], [0.0, 0.0, 0.0, 1.0], [0.1, 0.0, 0.0], [0.0, 1.0, 0.0]
        force, torque = [0.1, 0.2, 0.3], [0.01, 0.0, 0.0]

        def run():
            for _ in range(n):
                reset_pose(uid, pos, quat, cid)
                reset_vel(uid, lin, ang, cid)
                for _ in range(8):
                    if five_forces:
                        for _ in range(5):
                            apply_f(uid, -1, force, pos, wf, cid)
                    else:
                        get_pose(uid, cid)
                        apply_f(uid, -1, force, pos, wf, cid)
                        apply_t(uid, -1, torque, wf, cid)
                    step(cid)
                get_pose(uid, cid)
                get_vel(uid, cid)

        yield run
    finally:
        pybullet.disconnect(cid)


def _replica_clip(rep, obj, scenarios, cfg):
    """A function running forward + backward of the replica on the batch of ``scenarios``; ``obj`` one
    object or a list of one per scenario (a mixed batch)."""
    s = torch.tensor(np.stack([x.state0 for x in scenarios]), requires_grad=True)
    f = torch.tensor(np.stack([x.forces for x in scenarios]), requires_grad=True)
    c = torch.tensor(np.stack([x.contacts for x in scenarios]), requires_grad=True)
    objs = obj if isinstance(obj, list) else [obj] * len(scenarios)
    bodies = BodyBatch.from_objects(objs, cfg)

    def run():
        rep.rollout(bodies, s, f, c).states.square().sum().backward()

    return run


def _state_diff(a: np.ndarray, b: np.ndarray) -> float:
    d = np.abs(a - b)
    dq = np.minimum(np.abs(a[:, 3:7] - b[:, 3:7]), np.abs(a[:, 3:7] + b[:, 3:7]))
    return float(max(np.delete(d, np.s_[3:7], axis=1).max(), dq.max()))


def _first(j: FrameJacobian) -> FrameJacobian:
    return FrameJacobian(j.next_state[0], j.d_state[0], j.d_force[0], j.d_contact[0])


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def run(repeats: int = 7, seed: int = 0) -> dict:
    """Measure everything listed in the module docstring; returns the JSON-ready dict."""
    torch.set_num_threads(1)
    gen = np.random.default_rng(seed)
    cfg = SimConfig()
    pb, rep = make_simulator("pybullet"), make_simulator("torch")
    box, bunny = bench_objects()

    # --- PyBullet: one frame, the FD Jacobian and its raw-call limit
    sc = random_scenario(bunny, 1, gen)
    states = np.tile(sc.state0, (N_FD_ROLLOUTS, 1))
    forces = np.tile(sc.forces[0], (N_FD_ROLLOUTS, 1, 1))
    with _raw_rollouts(N_FD_ROLLOUTS, False) as raw, _raw_rollouts(N_FD_ROLLOUTS, True) as raw5:
        wall: dict = {}
        rollout_s, call_s, fd_s, raw_s, raw5_s = _interleaved_medians_s([
            lambda: pb.step_frames_object(bunny, states, forces, sc.contacts, cfg),
            lambda: pb.step_frame_object(bunny, sc.state0, sc.forces[0], sc.contacts, cfg),
            lambda: fd_frame_jacobian(pb, bunny, sc.state0, sc.forces[0], sc.contacts, cfg),
            raw, raw5], repeats, wall, ("pybullet_87_rollouts_s", "pybullet_step_frame_call_s",
                                        "fd_jacobian_s", "raw_rollouts_s", "raw_rollouts_5forces_s"))

    # --- a 10-frame clip: FD on PyBullet vs replica forward + backward
    clip = random_scenario(bunny, CLIP_FRAMES, gen)
    clip_states = pb.rollout_object(bunny, clip.state0, clip.forces, clip.contacts, cfg)

    def fd_clip():
        for t in range(CLIP_FRAMES):
            fd_frame_jacobian(pb, bunny, clip_states[t], clip.forces[t], clip.contacts, cfg)

    clip1 = _replica_clip(rep, bunny, [clip], cfg)
    batch64 = [random_scenario(bunny, CLIP_FRAMES, gen) for _ in range(64)]
    clip64 = _replica_clip(rep, bunny, batch64, cfg)
    fd_clip_s, b1_s, b64_s = _interleaved_medians_s(
        [fd_clip, clip1, clip64], repeats, wall,
        ("fd_pybullet_clip_s", "replica_clip_b1_s", "replica_clip_b64_batch_s"))
    fd_clip_ms, b1, b64 = fd_clip_s * 1e3, b1_s * 1e3, b64_s * 1e3 / 64

    # --- the batched layer: FD of 640 frames in one call, mixed batches, CasADi's frame Jacobian
    fd_scs = [random_scenario(bunny, 1, gen) for _ in range(FD_BATCH_FRAMES)]
    fd_bodies = BodyBatch.from_objects([bunny] * FD_BATCH_FRAMES, cfg)
    fd_in = tuple(np.stack([getattr(x, k)[0] if k == "forces" else getattr(x, k) for x in fd_scs])
                  for k in ("state0", "forces", "contacts"))
    mixed_objs = [box, bunny] * 32
    mixed_scs = [random_scenario(o, CLIP_FRAMES, gen) for o in mixed_objs]
    clip64_mixed = _replica_clip(rep, mixed_objs, mixed_scs, cfg)
    clip64_single = _replica_clip(rep, bunny, mixed_scs, cfg)  # same inputs, one object
    model = make_simulator("casadi").frame_model(bunny, cfg)

    def casadi_jac():
        for _ in range(CASADI_CALLS):
            model.linearise(sc.state0, sc.forces[0], sc.contacts)

    with _raw_rollouts(N_FD_ROLLOUTS, False) as raw:
        def raw_frames():  # the bare loop again, beside the batched call (same load)
            for _ in range(RAW_BESIDE_FRAMES):
                raw()

        fd640_s, raw_beside_s, mixed_s, single_s, casadi_s = _interleaved_medians_s(
            [lambda: fd_frame_jacobians(pb, fd_bodies, *fd_in), raw_frames, clip64_mixed, clip64_single,
             casadi_jac], max(1, min(repeats, 3)), wall,
            ("fd_jacobians_640_s", "raw_rollouts_64_frames_s", "exact_b64_mixed_s", "exact_b64_single_s",
             "casadi_200_jacobians_s"))
    fd_frame_ms = fd640_s * 1e3 / FD_BATCH_FRAMES
    raw_beside_ms = raw_beside_s * 1e3 / RAW_BESIDE_FRAMES

    # --- accuracy
    diffs = []
    for obj in (box, bunny):
        s30 = random_scenario(obj, 30, gen)
        diffs.append(_state_diff(pb.rollout_object(obj, s30.state0, s30.forces, s30.contacts, cfg),
                                 rep.rollout_object(obj, s30.state0, s30.forces, s30.contacts, cfg)))
    exact = _first(rep.frame_jacobians(BodyBatch.from_objects([bunny], cfg), sc.state0[None], sc.forces[:1],
                                       sc.contacts))
    small = fd_frame_jacobian(pb, bunny, sc.state0, sc.forces[0], sc.contacts, cfg, FDSteps(1e-5, 1e-5, 1e-5))
    paper = fd_frame_jacobian(pb, bunny, sc.state0, sc.forces[0], sc.contacts, cfg, FDSteps())
    blocks = ("d_state", "d_force", "d_contact")

    return {
        "pybullet_rollout_us": rollout_s / N_FD_ROLLOUTS * 1e6,
        "pybullet_step_frame_call_us": call_s * 1e6,
        "fd_jacobian_ms": fd_s * 1e3,
        "raw_rollouts_ms": raw_s * 1e3,
        "raw_rollouts_5forces_ms": raw5_s * 1e3,
        "fd_over_raw": fd_s / raw_s,
        "replica_fwd_bwd_ms_per_clip_b1": b1,
        "replica_fwd_bwd_ms_per_clip_b64": b64,
        "fd_pybullet_ms_per_clip": fd_clip_ms,
        "replica_speedup_vs_fd_per_clip": fd_clip_ms / b64,
        "max_abs_state_diff_vs_pybullet": max(diffs),
        "grad_max_rel_err_vs_fd": max(_rel(getattr(small, b), getattr(exact, b)) for b in blocks),
        "paper_h_rel_err": {b: _rel(getattr(paper, b), getattr(exact, b)) for b in blocks},
        "fd_jacobians_ms_per_frame": fd_frame_ms,
        "fd_batched_over_raw": fd_frame_ms / (raw_s * 1e3),
        "raw_rollouts_ms_beside_fd_batch": raw_beside_ms,
        "fd_batched_over_raw_beside": fd_frame_ms / raw_beside_ms,
        "fd_batched_over_single": fd_frame_ms / (fd_s * 1e3),
        "exact_vjp_ms_per_frame_b64": mixed_s * 1e3 / (64 * CLIP_FRAMES),
        "mixed_batch_overhead": mixed_s / single_s,
        "casadi_frame_jacobian_us": casadi_s * 1e6 / CASADI_CALLS,
        "targets": {
            "fd_batched<=1.0x_raw": fd_frame_ms <= raw_s * 1e3,
            "mixed_batch_overhead<=1.2": mixed_s / single_s <= 1.2,
            "exact_vjp_b64_ms_per_frame<=0.1": mixed_s * 1e3 / (64 * CLIP_FRAMES) <= 0.1,
            "fd_jacobian_ms<=3": fd_s * 1e3 <= 3.0,
            "fd_jacobian<=1.5x_raw": fd_s <= 1.5 * raw_s,
            "replica_b64_per_clip_ms<=1": b64 <= 1.0,
            "replica_speedup>=30": fd_clip_ms / b64 >= 30.0,
        },
        "wall_clock_medians": wall,
        "machine": {
            "torch_threads": torch.get_num_threads(),
            "timer": "time.process_time medians (one-core CPU time; wall clock in wall_clock_medians)",
            "note": "per-core numbers: torch.set_num_threads(1); PyBullet single-threaded; shared machine",
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "pybullet_api": pybullet.getAPIVersion(),
            "repeats": repeats,
        },
    }
