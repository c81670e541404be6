"""``forceopt bench ...``: performance measurements that print JSON (one object per run)."""

from __future__ import annotations

import json
from dataclasses import dataclass

from forceopt.cli.common import add_command, flag
from forceopt.errors import check_positive


@dataclass(frozen=True)
class PhysicsBenchFlags:
    """Flags of ``forceopt bench physics``."""

    json: bool = flag(False, "print one JSON object only (default: indented JSON with a header line)")
    repeats: int = flag(7, "timing repeats per measurement (the median is reported)")
    seed: int = flag(0, "seed of the random states, forces and contacts")


def run_physics(flags: PhysicsBenchFlags) -> int:
    from forceopt.bench.physics import run

    check_positive("--repeats", flags.repeats)
    result = run(repeats=int(flags.repeats), seed=int(flags.seed))
    if flags.json:
        print(json.dumps(result))
    else:
        print("# forceopt physics benchmark (medians, one CPU core; shared machines are noisy)")
        print(json.dumps(result, indent=2))
    return 0


@dataclass(frozen=True)
class AnnotateBenchFlags:
    """Flags of ``forceopt bench annotate``."""

    preset: str = flag("demo", "synthetic preset the annotation tools are measured on",
                       choices=("micro", "demo", "paper"))
    seed: int = flag(0, "generator seed")
    noise_px: float = flag(2.0, "annotation noise of the second run, px (the first is noise-free)")
    items: int = flag(200, "no-op items timed through the batch runner")


def run_annotate(flags: AnnotateBenchFlags) -> int:
    from forceopt.bench.annotate import run

    check_positive("--items", flags.items)
    print(json.dumps(run(flags.preset, int(flags.seed), (0.0, float(flags.noise_px)), int(flags.items))))
    return 0


@dataclass(frozen=True)
class DatasetBenchFlags:
    """Flags of ``forceopt bench dataset``."""

    seed: int = flag(0, "seed of the random recordings")
    recordings: int = flag(174, "recordings written (the paper's dataset has 174)")
    frames: int = flag(75, "frames per recording (174 x 75 = the paper's ~13k frames)")


def run_dataset(flags: DatasetBenchFlags) -> int:
    from forceopt.bench.dataset_io import run

    check_positive("--recordings", flags.recordings)
    check_positive("--frames", flags.frames)
    print(json.dumps(run(int(flags.seed), int(flags.recordings), int(flags.frames))))
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="performance benchmarks (JSON output)",
                                   description="Performance benchmarks; each prints one JSON object.")
    sub = parser.add_subparsers(dest="bench", metavar="BENCHMARK")
    add_command(sub, "physics", PhysicsBenchFlags, run_physics,
                help="PyBullet rollouts and finite-difference Jacobians vs the torch replica")
    add_command(sub, "annotate", AnnotateBenchFlags, run_annotate,
                help="accuracy of the PnP pose and contact-point tools, and batch-runner overhead")
    add_command(sub, "dataset", DatasetBenchFlags, run_dataset,
                help="DatasetForce write/open/load speed and size on disk at the paper's scale")
    parser.set_defaults(_handler=lambda ns: parser.print_help() or 2)
