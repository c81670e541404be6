"""Train a mode: ``python -m learn.train --mode joint|separate|gt-cp|cp-only|regress|init-pose
--preset tiny|paper [--data DIR] [--config FILE] [--resume|--overwrite] [LearnConfig flags]``.

Every LearnConfig field is a flag (``--help`` shows the first ones, ``--help-all`` all). What a run
writes into ``runs/learn/<name>/``, and how it resumes: :mod:`learn.training`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from forceopt.cli.common import add_config_flags, add_dataclass_args, flag
from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.configflags import apply, field_flags, given, mapping_values, read_settings
from forceopt.errors import ForceoptError
from learn import config as C
from learn.threads import HELP as THREADS_HELP
from learn.threads import apply as set_threads
from learn.threads import check as check_threads
from learn.training import RUNS, run

DEFAULT_PRESET = "tiny"  # the command's: a CPU run in minutes (LearnConfig's own defaults are the paper's)


@dataclass(frozen=True)
class TrainCommand:
    """What ``python -m learn.train`` does apart from the run's settings (LearnConfig, one flag per field:
    :func:`learn_flags`): which data, where the run folder is, resuming, few-shot."""

    data: str | None = flag(None, "DatasetForce root (default: the embedded demo data)")
    config: str = flag("", "a .toml or .json file of LearnConfig settings ([model], [train], ... tables), or a "
                           "run folder / its config.json (the settings it ran with); flags given override it")
    name: str | None = flag(None, "run name (default: <mode>-<preset>-s<seed>)")
    out: str = flag(str(RUNS), "parent of the run directory")
    resume: bool = flag(False, "continue the unfinished run in the run directory (refused if a setting changed)")
    overwrite: bool = flag(False, "start over: delete the run directory's earlier run first (only files runs write)")
    init_from: str | None = flag(None, "checkpoint to start from (few-shot)")
    shots: int = flag(0, "train on K recordings per object (few-shot)")
    pseudo_labels: str | None = flag(None, "pseudo-label file (regress)")
    threads: int | None = flag(None, THREADS_HELP)
    no_progress: bool = flag(False, "no progress bars")


# the flags `--help` shows first (every LearnConfig field has one: --help-all)
CLI_FIRST = ("mode", "preset", "backbone.name", "model.force_head", "model.motion", "model.contact_prior",
             "loss.kp", "train.epochs", "train.batch_size", "train.lr", "train.seed", "sim.grad")


def learn_flags() -> list:
    """One flag per LearnConfig field; its default the field's value in the command's default config
    (the ``tiny`` preset, ``joint`` mode)."""
    return field_flags(C.LearnConfig, C.preset(DEFAULT_PRESET, "joint"))


def saved_learn_settings(path: str | Path) -> dict:
    """The LearnConfig settings of a ``--config`` file: a .toml/.json mapping, or a run folder or its
    ``config.json`` (the run's resolved config under ``config``)."""
    data, saved = read_settings(path, "config.json")
    if saved:  # a run's: its keys a later version retired load with a warning
        return C.LearnConfig.from_dict(data, f"--config {path}").to_dict()
    return data


def make_config(args) -> C.LearnConfig:
    """The config a command line asks for: the preset for the mode (``--preset``, ``--mode``), then the
    ``--config`` file's settings, then every flag the user gave (a flag left out, and only that, keeps the
    value before it: ``--lr 0`` is 0, and refused by the config, not the preset's rate)."""
    values = {}
    if getattr(args, "config", ""):
        values = mapping_values(C.LearnConfig, saved_learn_settings(args.config), f"--config {args.config}")
    values.update(given(args))
    cfg = C.preset(values.pop(("preset",), DEFAULT_PRESET), values.pop(("mode",), "joint"))
    return apply(cfg, values)


def check_args(args) -> None:
    """The flags no config field checks, before any work (one line each)."""
    name = args.name
    if name is not None and (not name or name in (".", "..") or "/" in name or "\\" in name):
        raise ForceoptError(f"--name: {name!r} must be one folder name (no '/', not '.' or '..')")
    check_threads(args.threads)
    if args.shots < 0:
        raise ForceoptError(f"--shots: must be >= 0 (0 = every recording), got {args.shots}")
    if args.init_from is not None and not Path(args.init_from).is_file():
        raise ForceoptError(f"--init-from: {args.init_from} does not exist")
    if args.pseudo_labels is not None and not Path(args.pseudo_labels).is_file():
        raise ForceoptError(f"--pseudo-labels: {args.pseudo_labels} does not exist; make it with "
                            "`forceopt fit --split train --data DIR --out DIR`")


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m learn.train", description=__doc__.split("\n\n")[0])
    add_dataclass_args(p, TrainCommand)
    add_config_flags(p, learn_flags(), CLI_FIRST, "run settings (LearnConfig)")
    return p


def run_dir_of(args, cfg: C.LearnConfig) -> Path:
    """The run folder: ``--out`` / (``--name`` or ``<mode>-<preset>-s<seed>``)."""
    return Path(args.out) / (args.name or f"{cfg.mode}-{cfg.preset}-s{cfg.train.seed}")


def main(argv=None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")  # the run writes its plots to files, never to a window
    args = parser().parse_args(argv)

    def body() -> int:
        check_args(args)
        cfg = make_config(args)
        set_threads(args.threads, cfg.train.batch_size, cfg.model.hidden)  # before torch's first op
        run_dir = run_dir_of(args, cfg)
        test = run(cfg, args.data, run_dir, args.pseudo_labels, args.resume, args.init_from, args.shots,
                   progress=not args.no_progress, overwrite=args.overwrite)
        if test is None:  # a non-zero rank of a distributed run
            return 0
        baselines = {k: v["overall"] for k, v in test["baselines"].items()}
        print(json.dumps({"run": str(run_dir), "test": test["model"]["overall"], "baselines": baselines},
                         sort_keys=True))
        return 0

    return run_guarded("learn.train", body, interrupted="interrupted (an unfinished run continues with "
                       "--resume)")


if __name__ == "__main__":
    sys.exit(main())
