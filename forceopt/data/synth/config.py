"""What the synthetic benchmark generates: :class:`SynthConfig` and its presets.

Presets:
    ``paper``  mirrors the paper's supplementary Table (dataset statistics): the 8 objects (as
               procedural stand-ins), per object and split the same number of recordings (one distinct
               grasp each) and the same total frame count, recordings of varying length — 13 254
               frames; 111/35/32 recordings (train/test/val): the Table's per-object test counts sum to
               35 although its total row (and the paper's text) say 31; the per-object rows are used.
    ``demo``   2 objects, 6 recordings of 20–30 frames, every split non-empty; generates in well under a
               minute; the embedded default dataset.
    ``micro``  1 object, 3 recordings of 12 frames (one per split): for tests.
Every preset is deterministic in its seed: same seed and overrides -> byte-identical files.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from forceopt.conventions import FORCE_FRAMES, UNRECORDED_FORCE_FRAME
from forceopt.errors import ForceoptError, check_choice

MOTION_KINDS = ("lift_place", "tilt_pour", "rotate", "shake", "slide")


@dataclass(frozen=True)
class SplitPlan:
    """``n_recordings`` recordings of one object in one split, ``n_frames`` frames in total (each
    recording at least ``SynthConfig.min_frames`` long)."""

    object_name: str
    split: str
    n_recordings: int
    n_frames: int


# The paper's supplementary Table: object -> (train, test, val) as (#frames, #distinct contact points).
PAPER_TABLE: dict[str, tuple[tuple[int, int], tuple[int, int], tuple[int, int]]] = {
    "019_pitcher_base": ((843, 12), (135, 4), (219, 3)),
    "021_bleach_cleanser": ((994, 15), (298, 5), (217, 3)),
    "027_skillet": ((904, 12), (336, 4), (397, 4)),
    "035_power_drill": ((1202, 14), (351, 4), (344, 5)),
    "048_hammer": ((970, 13), (297, 4), (302, 4)),
    "072-a_toy_airplane": ((1762, 19), (444, 6), (339, 6)),
    "005_tomato_soup_can": ((634, 12), (224, 3), (352, 3)),
    "006_mustard_bottle": ((1007, 14), (299, 5), (384, 4)),
}


STANDIN = "standin_"  # catalogue prefix of the procedural stand-ins


def paper_plan() -> tuple[SplitPlan, ...]:
    plans = []
    for name, rows in PAPER_TABLE.items():
        for split, (frames, count) in zip(("train", "test", "val"), rows):
            plans.append(SplitPlan(STANDIN + name, split, count, frames))
    return tuple(plans)


@dataclass(frozen=True)
class SynthConfig:
    """Everything the generator's output depends on (saved as the dataset's generator config).

    Objects are YCB names resolved through the catalogue (procedural stand-ins). Units: px at 1920×1080,
    N, m, rad.

    Attributes:
        preset: the preset this configuration started from.
        seed: root seed; every random draw derives from it.
        plan: the recordings to make, per object and split.
        min_frames: shortest recording (≥ clip_length so every recording holds a clip).
        clip_length: L of the start states written for the reader.
        fps, sim_hz: video and simulation rates.
        force_frame: the simulator's force frame ("world" or "body", :class:`forceopt.sim.SimConfig`),
            recorded in the dataset's config; a fit of the data follows it. "body" by default: a
            finger's force turns with the object it touches, and held in the body frame the squeeze is
            an exact null space, so the frame-start net wrench is exactly what the motion determines
            (on the fit benchmark the minimum-norm median net-torque error is 0.63 % vs 2.46 % with
            "world"). "world" is the authors' PhysicsEnv convention (their DatasetForce data).
        mu: friction coefficient of the fingertips.
        min_normal: smallest normal force of every finger, N.
        grip_range: (lo, hi) N, range of the per-recording mean squeeze (target normal force per finger).
            Kept modest on purpose: with ``force_frame="world"``, world-fixed forces squeezing a body
            are an unstable equilibrium (perturbations grow like exp(t·sqrt(d·f/I)), d the grip
            width), so a strong squeeze makes rollouts from a clip's start state hypersensitive (in
            the body frame a squeeze exerts no wrench at all).
        grip_variation: relative amplitude of the slow per-finger variation of the squeeze.
        motion_kinds: the motion families drawn from (see motions.py).
        depth_range: (near, far) m, depth of the object's initial COM in front of the camera.
        noise_px: σ of the Gaussian keypoint and fingertip annotation noise, px.
        drop_prob: probability that a visible point is left unannotated.
        outlier_prob: probability that an annotated point is an outlier.
        outlier_px: outlier offset magnitude (uniform in [outlier_px/2, outlier_px]), px.
        pose_noise_m, pose_noise_rad: σ of the perturbation of the pose annotation (0: true pose).
        render: render the 224×224 frames (False writes no images: faster, for tests of the physics).
        image_size: render side, px.
        fingertip_radius: radius of the rendered (and occluding) fingertip spheres, m.
        max_grasp_tries: grasps (each with a new motion) drawn per recording before giving up.
        max_force: N, a grasp+motion needing a larger fingertip force is redrawn.
        max_position_error, max_rotation_error: m, rad; a motion the simulated object strays from
            farther is redrawn (see inverse_dynamics.TrackingLimits).
    """

    preset: str = "demo"
    seed: int = 0
    plan: tuple[SplitPlan, ...] = ()
    min_frames: int = 12
    clip_length: int = 10
    fps: int = 30
    sim_hz: int = 240
    force_frame: str = "body"
    mu: float = 0.8
    min_normal: float = 0.2
    grip_range: tuple[float, float] = (0.5, 2.0)
    grip_variation: float = 0.3
    motion_kinds: tuple[str, ...] = MOTION_KINDS
    depth_range: tuple[float, float] = (0.55, 0.9)
    noise_px: float = 2.0
    drop_prob: float = 0.02
    outlier_prob: float = 0.005
    outlier_px: float = 80.0
    pose_noise_m: float = 0.0
    pose_noise_rad: float = 0.0
    render: bool = True
    image_size: int = 224
    fingertip_radius: float = 0.009
    max_grasp_tries: int = 50
    max_force: float = 150.0
    max_position_error: float = 0.01
    max_rotation_error: float = 0.1

    def __post_init__(self):
        if self.min_frames < max(2, self.clip_length):
            raise ForceoptError(f"min_frames: must be >= clip_length ({self.clip_length}), got {self.min_frames}")
        for p in self.plan:
            if p.n_recordings < 1 or p.n_frames < p.n_recordings * self.min_frames:
                raise ForceoptError(f"plan {p.object_name}/{p.split}: {p.n_frames} frames cannot make "
                                    f"{p.n_recordings} recordings of >= {self.min_frames} frames")
        unknown = set(self.motion_kinds) - set(MOTION_KINDS)
        if unknown or not self.motion_kinds:
            raise ForceoptError(f"motion_kinds: unknown {sorted(unknown)}; choose from {MOTION_KINDS}")
        for name in ("noise_px", "outlier_px", "pose_noise_m", "pose_noise_rad", "min_normal"):
            if not getattr(self, name) >= 0:
                raise ForceoptError(f"{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("drop_prob", "outlier_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ForceoptError(f"{name}: must be a probability in [0, 1], got {getattr(self, name)}")
        check_choice("force_frame", self.force_frame, FORCE_FRAMES)
        if not self.mu > 0:
            raise ForceoptError(f"mu: must be > 0, got {self.mu}")
        if not 0 < self.depth_range[0] < self.depth_range[1]:
            raise ForceoptError(f"depth_range: expected 0 < near < far, got {self.depth_range}")
        if not 0 <= self.grip_range[0] <= self.grip_range[1]:
            raise ForceoptError(f"grip_range: expected 0 <= lo <= hi, got {self.grip_range}")

    def to_dict(self) -> dict:
        """JSON-ready form (what ``synthetic/config.json`` stores under ``generator``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SynthConfig:
        """Inverse of :meth:`to_dict`; a dataset's ``generator`` entry (with its per-recording
        ``recordings`` summary, ignored) reloads the configuration that made it. Unknown keys raise."""
        d = {k: v for k, v in d.items() if k != "recordings"}
        # A configuration saved before the frame was recorded made world-frame data, whatever today's default.
        d.setdefault("force_frame", UNRECORDED_FORCE_FRAME)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise ForceoptError(f"synth config: unknown keys {sorted(unknown)}")
        if "plan" in d:
            d["plan"] = tuple(p if isinstance(p, SplitPlan) else SplitPlan(**p) for p in d["plan"])
        for key in ("grip_range", "depth_range", "motion_kinds"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


def _demo_plan() -> tuple[SplitPlan, ...]:
    can, hammer = STANDIN + "005_tomato_soup_can", STANDIN + "048_hammer"
    return (SplitPlan(can, "train", 2, 50), SplitPlan(can, "test", 1, 24),
            SplitPlan(hammer, "train", 1, 28), SplitPlan(hammer, "val", 1, 26), SplitPlan(hammer, "test", 1, 22))


PRESETS = {
    "paper": lambda: SynthConfig(preset="paper", plan=paper_plan()),
    "demo": lambda: SynthConfig(preset="demo", plan=_demo_plan(), min_frames=20),
    "micro": lambda: SynthConfig(preset="micro", plan=tuple(
        SplitPlan(STANDIN + "005_tomato_soup_can", s, 1, 12) for s in ("train", "val", "test"))),
}


def plan_for_objects(plan: tuple[SplitPlan, ...], names: tuple[str, ...]) -> tuple[SplitPlan, ...]:
    """The preset's ``plan`` made for the objects ``names`` (stand-ins or novel objects, by catalogue name).

    A name the preset already holds keeps its own rows; every other name takes the rows (splits,
    recordings, frames) of the preset's objects in turn, cycling, so the preset's per-object sizes and
    split mix carry over to any object. Raises ForceoptError on an unknown or repeated name.
    """
    from forceopt.objects.catalogue import list_objects

    valid = list_objects("all")
    if not names:
        raise ForceoptError(f"objects: expected at least one name; valid: {', '.join(valid)}")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise ForceoptError(f"objects: unknown {', '.join(repr(n) for n in unknown)}; valid: {', '.join(valid)}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ForceoptError(f"objects: {', '.join(repr(n) for n in repeated)} given more than once")
    preset_objects = list(dict.fromkeys(p.object_name for p in plan))
    donors = [o for o in preset_objects if o not in names] or preset_objects
    out, k = [], 0
    for name in names:
        if name in preset_objects:
            donor = name
        else:
            donor, k = donors[k % len(donors)], k + 1
        out += [dataclasses.replace(p, object_name=name) for p in plan if p.object_name == donor]
    return tuple(out)


def make_config(preset: str = "demo", seed: int = 0, objects: tuple[str, ...] | None = None,
                **overrides) -> SynthConfig:
    """The preset's configuration with ``seed`` and ``overrides`` (SynthConfig field names) applied;
    ``objects`` (catalogue names) replaces the preset's objects (:func:`plan_for_objects`)."""
    if preset not in PRESETS:
        raise ForceoptError(f"preset: unknown {preset!r}; choose from {sorted(PRESETS)}")
    fields = {f.name for f in dataclasses.fields(SynthConfig)}
    unknown = set(overrides) - fields
    if unknown:
        raise ForceoptError(f"synth overrides: unknown settings {sorted(unknown)}; valid: {sorted(fields)}")
    base = PRESETS[preset]()
    cfg = dataclasses.replace(base, seed=int(seed), **overrides)
    if isinstance(cfg.plan, list):
        cfg = dataclasses.replace(cfg, plan=tuple(cfg.plan))
    if objects is not None:
        cfg = dataclasses.replace(cfg, plan=plan_for_objects(cfg.plan, tuple(objects)))
    return cfg
