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


def register(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="performance benchmarks (JSON output)",
                                   description="Performance benchmarks; each prints one JSON object.")
    sub = parser.add_subparsers(dest="bench", metavar="BENCHMARK")
    add_command(sub, "physics", PhysicsBenchFlags, run_physics,
                help="PyBullet rollouts and finite-difference Jacobians vs the torch replica")
    parser.set_defaults(_handler=lambda ns: parser.print_help() or 2)
