"""``forceopt data synth``: generate the synthetic benchmark (DatasetForce layout + ground truth).

Registered by ``forceopt data`` through :func:`register_synth`. The resolved generator configuration is
saved in the output's ``synthetic/config.json``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from forceopt.cli.common import add_command, flag, out_dir
from forceopt.data.synth.config import PRESETS
from forceopt.errors import ForceoptError

OPTIONAL = ("noise_px", "drop_prob", "outlier_prob", "outlier_px", "pose_noise_m", "pose_noise_rad", "mu",
            "force_frame")


@dataclass(frozen=True)
class SynthFlags:
    preset: str = flag("demo", "what to generate: paper mirrors the paper's dataset table (~13k frames), "
                       "demo is small, micro is for tests", choices=sorted(PRESETS))
    out: Path | None = flag(None, "output dataset root, created (default: runs/synth/<preset>-seed<seed>)")  # noqa: RUF009
    objects: str | None = flag(None, "comma-separated object names replacing the preset's (stand-ins and "
                               "novel objects; an unknown name lists the valid ones); each takes the preset's "
                               "recording sizes and splits")
    seed: int = flag(0, "root seed; the same seed gives byte-identical files")
    noise_px: float | None = flag(None, "σ of the annotation noise, px at 1920x1080 (default: the preset's)")
    drop_prob: float | None = flag(None, "probability a visible point is left unannotated (default: preset's)")
    outlier_prob: float | None = flag(None, "probability an annotation is an outlier (default: preset's)")
    outlier_px: float | None = flag(None, "outlier displacement magnitude, px (default: the preset's)")
    pose_noise_m: float | None = flag(None, "σ of the pose-annotation position noise, m (default 0: true pose)")
    pose_noise_rad: float | None = flag(None, "σ of the pose-annotation rotation noise, rad (default 0)")
    mu: float | None = flag(None, "fingertip friction coefficient (default: the preset's)")
    force_frame: str | None = flag(None, "frame each frame's forces are held in over its substeps: body (default: "
                                   "they turn with the object) or world (the authors' convention); recorded in "
                                   "the dataset, and a fit follows it", choices=("body", "world"))
    jobs: int = flag(1, "worker processes (the output does not depend on it)")
    no_render: bool = flag(False, "write no images (annotations and ground truth only)")
    quiet: bool = flag(False, "no progress bar")
    overwrite: bool = flag(False, "replace a non-empty --out (the new dataset is built beside it and swapped in)")


def _generate_into(out: Path, overwrite: bool, build) -> None:
    """Build the dataset in a hidden sibling folder and move it into place: an interrupted run leaves
    ``out`` as it was, and ``--overwrite`` never mixes old files (images) with new annotations."""
    import os
    import shutil
    import tempfile

    from forceopt.data.fileio import check_output_dir

    check_output_dir(out)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ForceoptError(f"--out {out}: the folder is not empty; pass --overwrite to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.synth-", dir=out.parent))
    try:
        build(work / "dataset")
        old = None
        if out.exists():
            old = work / "old"
            os.rename(out, old)
        os.rename(work / "dataset", out)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_synth(f: SynthFlags) -> int:
    from forceopt.data.synth import generate, make_config

    out = out_dir(f.out, "synth", f"{f.preset}-seed{f.seed}")
    overrides = {k: getattr(f, k) for k in OPTIONAL if getattr(f, k) is not None}
    if f.no_render:
        overrides["render"] = False
    if f.objects is not None:
        overrides["objects"] = tuple(n.strip() for n in f.objects.split(",") if n.strip())
    cfg = make_config(f.preset, f.seed, **overrides)  # validate before any work
    t0 = time.perf_counter()
    _generate_into(out, f.overwrite,
                   lambda tmp: generate(f.preset, f.seed, tmp, progress=not f.quiet, jobs=f.jobs, **overrides))
    elapsed = time.perf_counter() - t0
    frames = sum(p.n_frames for p in cfg.plan)
    recordings = sum(p.n_recordings for p in cfg.plan)
    print(f"{out}\t{recordings} recordings\t{frames} frames\t{elapsed:.1f} s\t{frames / elapsed:.1f} frames/s",
          file=sys.stdout)
    return 0


def register_synth(data_subparsers) -> None:
    """Add ``synth`` to the ``forceopt data`` subcommands."""
    add_command(data_subparsers, "synth", SynthFlags, run_synth,
                "generate a synthetic DatasetForce dataset whose true forces, states and contacts are known")
