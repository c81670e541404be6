"""The paper's tables as experiments: ``python -m learn.experiments --preset tiny|standard|converge|paper
[--only NAME[,NAME]] [--seeds N] [--out DIR]``."""

from __future__ import annotations

import json
from pathlib import Path

from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.errors import ForceoptError
from learn.experiments.catalog import EXPERIMENTS
from learn.experiments.presets import PRESETS
from learn.experiments.sweep import run_preset
from learn.threads import HELP as THREADS_HELP
from learn.threads import apply as set_threads


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m learn.experiments", description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="tiny", help=f"one of {', '.join(PRESETS)}")
    p.add_argument("--only", default=None, help=f"comma-separated experiments ({', '.join(EXPERIMENTS)})")
    p.add_argument("--seeds", type=int, default=None, help="training seeds per row (default: the preset's)")
    p.add_argument("--out", default="runs/learn/experiments", help="parent of the runs and records")
    p.add_argument("--results", default=None, help="where the tables go (default: <out>/<preset>/results; "
                   "the committed ones: results/learn for standard, results/learn/tiny for tiny)")
    p.add_argument("--tables-only", action="store_true", help="tabulate the finished runs; train nothing")
    p.add_argument("--threads", type=int, default=None, help=THREADS_HELP)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)

    def body() -> int:
        if args.preset not in PRESETS:
            raise ForceoptError(f"--preset: unknown {args.preset!r}; choose one of {', '.join(PRESETS)}")
        only = tuple(x for x in (args.only or "").split(",") if x)
        preset = PRESETS[args.preset]
        from learn.config import preset as learn_preset

        widths = learn_preset(preset.learn_preset, "joint")  # every run of a sweep has the preset's widths
        set_threads(args.threads, widths.train.batch_size, widths.model.hidden)
        seeds = preset.seeds if args.seeds is None else args.seeds
        # the tables record the command that rewrites them, --results included
        command = f"python -m learn.experiments --preset {preset.name} --seeds {seeds}" + \
            (f" --only {','.join(only)}" if only else "") + (f" --results {args.results}" if args.results else "")
        import matplotlib

        matplotlib.use("Agg")  # the figures are files: no display needed, none opened
        written = run_preset(preset, only, args.seeds, Path(args.out), args.results and Path(args.results),
                             progress=not args.no_progress, command=command, train=not args.tables_only)
        print(json.dumps({k: str(v) for k, v in written.items()}, sort_keys=True))
        return 0

    return run_guarded("learn.experiments", body)
