"""The synthetic benchmark: recordings whose true forces, states and contact points are known.

Per recording (one object, one grasp, one split):
    grasp (grasps.py) -> target motion in view (motions.py) -> squeeze targets -> forces by closed-loop
    inverse dynamics through PyBullet (inverse_dynamics.py) -> ground-truth states = a PyBullet rollout
    of those forces -> annotations (annotate.py) -> frames (render.py).
A grasp whose motion needs a wrench the friction cones cannot give is discarded and redrawn (with a new
motion). Each recording has its own grasp, so the splits' grasp configurations are disjoint, as in the
paper. All draws come from per-recording generators seeded by (seed, plan row, recording), so a
recording does not depend on the ones before it and the same seed gives byte-identical files.
"""

from __future__ import annotations

import datetime as _dt
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from forceopt.data.datasetforce import DatasetConfig, image_path, timestamps_at_fps, write_dataset
from forceopt.data.datasetforce_write import JPEG_QUALITY
from forceopt.data.fileio import atomic_write_bytes
from forceopt.data.recording import Recording
from forceopt.data.synth.annotate import AnnotationNoise, add_noise, perturb_poses, project_visible
from forceopt.data.synth.config import SplitPlan, SynthConfig, make_config
from forceopt.data.synth.grasps import Grasp, sample_grasp
from forceopt.data.synth.inverse_dynamics import Tracking, TrackingLimits, sample_grip, track
from forceopt.data.synth.motions import place_motion
from forceopt.data.synth.render import Renderer, fingertip_centres
from forceopt.errors import ForceoptError
from forceopt.geometry.camera import DATASETFORCE_CAMERA, Camera
from forceopt.objects.catalogue import get_object
from forceopt.objects.rigid import RigidObject
from forceopt.sim import SimConfig, make_simulator
from forceopt.wrench import WrenchDistributor

EPOCH = _dt.datetime(2020, 1, 1, 9, 0, 0)  # first recording's start time
RECORDING_GAP = _dt.timedelta(minutes=30)  # start-to-start spacing of an object's recordings
OBJECT_GAP = _dt.timedelta(days=1)  # each object records on its own day: DatasetForce's start-state
# lists are per split, not per object, so times must be unique across objects


@dataclass(frozen=True)
class SynthRecording:
    """One generated recording and what made it (before writing).

    Attributes:
        recording: the annotated Recording with ground truth.
        grasp: the grasp (contacts and inward normals, object frame).
        motion_kind: the target motion's family.
        tracking: the inverse-dynamics result (its states equal the ground truth bit for bit).
        frames: N JPEG-encoded renders (the dataset's image files, quality ``JPEG_QUALITY`` as the
            writer uses), or None when rendering is off; :meth:`decoded_frames` gives the pixels.
            Encoded right away so a ``paper`` run holds ~70 MB of frames instead of ~2 GB.
    """

    recording: Recording
    grasp: Grasp
    motion_kind: str
    tracking: Tracking
    frames: tuple[bytes, ...] | None

    def decoded_frames(self) -> np.ndarray | None:
        """(N, S, S, 3) uint8 RGB frames, or None."""
        if self.frames is None:
            return None
        return np.stack([np.asarray(Image.open(io.BytesIO(b)).convert("RGB")) for b in self.frames])


def _jpeg(frame: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(frame, "RGB").save(buf, format="JPEG", quality=JPEG_QUALITY)
    return buf.getvalue()


def recording_lengths(plan: SplitPlan, min_frames: int, rng: np.random.Generator) -> list[int]:
    """Split ``plan.n_frames`` into ``plan.n_recordings`` lengths ≥ ``min_frames`` (varying, summing exactly)."""
    spare = plan.n_frames - plan.n_recordings * min_frames
    extra = rng.multinomial(spare, rng.dirichlet(np.full(plan.n_recordings, 4.0)))
    return [int(min_frames + e) for e in extra]


def _noise(cfg: SynthConfig) -> AnnotationNoise:
    return AnnotationNoise(cfg.noise_px, cfg.drop_prob, cfg.outlier_prob, cfg.outlier_px)


def make_recording(obj: RigidObject, split: str, clip_ind: int, n_frames: int, cfg: SynthConfig,
                   rng: np.random.Generator, simulator, sim_config: SimConfig, camera: Camera,
                   distributor: WrenchDistributor, renderer: Renderer | None,
                   start: _dt.datetime = EPOCH) -> SynthRecording:
    """One recording of ``n_frames`` frames (see the module docstring) whose first frame is at ``start``;
    ``rng`` is its only source of randomness."""
    gravity = np.asarray(sim_config.gravity, float)
    limits = TrackingLimits(cfg.max_force, cfg.max_position_error, cfg.max_rotation_error)
    for attempt in range(cfg.max_grasp_tries):
        grasp = sample_grasp(obj, rng, cfg.mu, cfg.min_normal, cfg.max_grasp_tries)
        kind = str(cfg.motion_kinds[rng.integers(len(cfg.motion_kinds))])
        _, traj = place_motion(obj, kind, n_frames, cfg.fps, camera, gravity, cfg.depth_range, rng)
        grip = sample_grip(n_frames - 1, cfg.fps, cfg.grip_range, cfg.grip_variation, rng)
        tracking = track(obj, grasp, traj, grip, simulator, sim_config, distributor, limits=limits)
        if tracking.ok:
            break
    else:
        raise ForceoptError(f"{obj.name}: no grasp could perform a motion within the friction cones "
                            f"(mu={cfg.mu}) and the limits (max_force={cfg.max_force} N, tracking "
                            f"{cfg.max_position_error} m / {cfg.max_rotation_error} rad) in "
                            f"{cfg.max_grasp_tries} tries")
    # The ground truth is a fresh rollout of the forces (identical to the loop's states: same chain).
    states = simulator.rollout_object(obj, tracking.states[0], tracking.forces, grasp.contacts, sim_config)
    pos, quat = states[:, 0:3], states[:, 3:7]
    tips = fingertip_centres(grasp.contacts, grasp.normals, cfg.fingertip_radius)
    kp, kp_vis = project_visible(obj, pos, quat, obj.keypoints, camera, tips, cfg.fingertip_radius)
    kp, kp_vis = add_noise(kp, kp_vis, _noise(cfg), camera, rng)
    ft, ft_vis = project_visible(obj, pos, quat, grasp.contacts, camera, tips, cfg.fingertip_radius,
                                 own_sphere=np.arange(len(grasp.contacts)))
    ft, _ = add_noise(ft, ft_vis, _noise(cfg), camera, rng)
    poses = perturb_poses(states[:, 0:7], cfg.pose_noise_m, cfg.pose_noise_rad, rng)
    times = timestamps_at_fps(start, n_frames, cfg.fps)
    rec = Recording(
        object_name=obj.name, clip_ind=clip_ind, split=split, fps=cfg.fps, timestamps=times,
        image_paths=tuple(image_path(obj.name, clip_ind, t) for t in times),
        keypoints_px=kp, visible=kp_vis, poses=poses, contacts=grasp.contacts.copy(),
        gt_states=states, gt_forces=tracking.forces.copy(), fingertips_px=ft,
        meta={"motion": kind, "attempts": attempt + 1},
    )
    frames = None
    if renderer is not None:
        frames = tuple(_jpeg(renderer.render(s[0:3], s[3:7], tips)) for s in states)
    return SynthRecording(rec, grasp, kind, tracking, frames)


@dataclass(frozen=True)
class _Job:
    """One recording to make: plan row ``row``, its ``index``-th recording, object clip ``clip``."""

    object_name: str
    split: str
    row: int
    index: int
    clip: int
    n_frames: int
    start: _dt.datetime


def _jobs(cfg: SynthConfig) -> list[_Job]:
    objects: list[str] = []
    next_clip: dict[str, int] = {}
    jobs = []
    for row, plan in enumerate(cfg.plan):
        if plan.object_name not in objects:
            objects.append(plan.object_name)
        lengths = recording_lengths(plan, cfg.min_frames, np.random.default_rng([cfg.seed, row, 2**31 - 1]))
        for i, n in enumerate(lengths):
            clip = next_clip.get(plan.object_name, 0)
            next_clip[plan.object_name] = clip + 1
            start = EPOCH + objects.index(plan.object_name) * OBJECT_GAP + clip * RECORDING_GAP
            jobs.append(_Job(plan.object_name, plan.split, row, i, clip, n, start))
    return jobs


def _run_jobs(jobs: list[_Job], cfg: SynthConfig, camera: Camera, simulator_name: str,
              progress: bool = False) -> list[SynthRecording]:
    """Make ``jobs`` in order with one simulator, SOCP and renderer per object (reused across them)."""
    sim_config = SimConfig(fps=cfg.fps, sim_hz=cfg.sim_hz, force_frame=cfg.force_frame)
    simulator = make_simulator(simulator_name)
    distributor = WrenchDistributor(5, mu=cfg.mu, min_normal=cfg.min_normal)
    renderers: dict[str, Renderer] = {}
    out = []
    try:
        for job in tqdm(jobs, desc="synth", unit="rec", disable=not progress):
            obj = get_object(job.object_name)
            renderer = None
            if cfg.render:
                if job.object_name not in renderers:
                    renderers[job.object_name] = Renderer(obj, camera, cfg.image_size, cfg.fingertip_radius)
                renderer = renderers[job.object_name]
            rng = np.random.default_rng([cfg.seed, job.row, job.index])
            out.append(make_recording(obj, job.split, job.clip, job.n_frames, cfg, rng, simulator, sim_config,
                                      camera, distributor, renderer, job.start))
    finally:
        for r in renderers.values():
            r.close()
    return out


def synthesize(cfg: SynthConfig, camera: Camera = DATASETFORCE_CAMERA, progress: bool = True,
               simulator_name: str = "pybullet", jobs: int = 1) -> tuple[list[SynthRecording], dict[str, RigidObject]]:
    """All recordings of ``cfg.plan`` in memory, and the objects by name.

    ``jobs`` > 1 makes recordings in that many worker processes (joblib); the result does not depend on
    it, since every recording draws from its own seeded generator.
    """
    if not cfg.plan:
        raise ForceoptError("synth config: plan is empty (no recordings to make)")
    if jobs < 1:
        raise ForceoptError(f"jobs: must be a positive number of processes, got {jobs}")
    todo = _jobs(cfg)
    objects = {j.object_name: get_object(j.object_name) for j in todo}
    if jobs == 1:
        return _run_jobs(todo, cfg, camera, simulator_name, progress), objects
    from joblib import Parallel, delayed

    chunk = 4  # recordings per task: amortises the per-task setup, keeps the progress bar moving
    tasks = [todo[i:i + chunk] for i in range(0, len(todo), chunk)]
    results = Parallel(n_jobs=jobs, return_as="generator")(
        delayed(_run_jobs)(t, cfg, camera, simulator_name) for t in tasks)
    out = []
    for part in tqdm(results, total=len(tasks), desc=f"synth ({jobs} jobs)", unit="task", disable=not progress):
        out.extend(part)
    return out, objects


def _summary(recs: list[SynthRecording]) -> list[dict]:
    return [{"object": r.recording.object_name, "clip_ind": int(r.recording.clip_ind),
             "split": r.recording.split, "n_frames": int(r.recording.n_frames), "motion": r.motion_kind,
             "attempts": int(r.recording.meta["attempts"]),
             "max_force_n": float(np.linalg.norm(r.recording.gt_forces, axis=-1).max()),
             "max_position_error_m": float(r.tracking.position_error.max()),
             "max_rotation_error_rad": float(r.tracking.rotation_error.max())} for r in recs]


def generate(preset: str = "demo", seed: int = 0, out: Path | str = Path("synth_demo"), progress: bool = True,
             jobs: int = 1, **overrides) -> Path:
    """Generate a synthetic DatasetForce dataset under ``out`` and return ``out``.

    Args:
        preset: "demo", "paper" or "micro" (see :mod:`forceopt.data.synth.config`).
        seed: root seed (same seed and overrides -> byte-identical files).
        out: dataset root (created; files this generator owns are replaced).
        jobs: worker processes (the files do not depend on it).
        overrides: :class:`SynthConfig` fields, e.g. ``noise_px=0.0``, and ``objects`` (catalogue names
            replacing the preset's objects, see :func:`forceopt.data.synth.config.plan_for_objects`).
    Writes the DatasetForce layout, ``synthetic/ground_truth.npz`` (true states and forces per
    recording) and ``synthetic/config.json`` (camera, gravity, simulation settings and this generator's
    resolved configuration plus a per-recording summary).
    """
    cfg = make_config(preset, seed, **overrides)
    recs, objects = synthesize(cfg, progress=progress, jobs=jobs)
    out = Path(out)
    sim_config = SimConfig(fps=cfg.fps, sim_hz=cfg.sim_hz, force_frame=cfg.force_frame)
    generator = cfg.to_dict() | {"recordings": _summary(recs)}
    config = DatasetConfig(camera=DATASETFORCE_CAMERA, gravity=sim_config.gravity, sim=sim_config,
                           generator=generator)
    write_dataset(out, [r.recording for r in recs], objects, config, images=None, clip_length=cfg.clip_length)
    for r in recs:  # the frames are already JPEG files' bytes
        for rel, data in zip(r.recording.image_paths, r.frames or ()):
            atomic_write_bytes(out / rel, data)
    return out
