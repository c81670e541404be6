"""``forceopt data list|show`` (and ``data synth`` when the generator's CLI module exists).

``list`` prints one sequence per line: the id first, then tab-separated object, split and frame
count, so ``forceopt data list | cut -f1`` gives the ids. Without ``--data`` both use the embedded
demo dataset (:mod:`forceopt.data.default`).
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

from forceopt.cli.common import FPS_HELP, OUT_HELP, STRICT_HELP, add_command, flag, open_reader, out_dir
from forceopt.data.fileio import atomic_write_json, check_output_dir
from forceopt.data.sequence import SPLITS
from forceopt.errors import ForceoptError

DATA_HELP = "dataset root in the DatasetForce layout (default: the embedded demo dataset)"


@dataclass(frozen=True)
class ListFlags:
    data: str = flag("", DATA_HELP)
    split: str | None = flag(None, "only the sequences of this split", choices=SPLITS)
    clip_length: int = flag(10, "frames per sequence")
    fps: int | None = flag(None, FPS_HELP)
    strict: bool = flag(False, STRICT_HELP)


@dataclass(frozen=True)
class ShowFlags:
    sequence: str = flag("", "sequence id (see `forceopt data list`)")
    data: str = flag("", DATA_HELP)
    out: str = flag("", OUT_HELP.format("runs/show/<sequence>"))
    clip_length: int = flag(10, "frames per sequence")
    force_scale: float | None = flag(None, "force arrow length per newton, m/N (default: the clip's "
                                            "longest arrow spans 0.6 of the object's size in the frame)")
    fps: int | None = flag(None, FPS_HELP)
    strict: bool = flag(False, STRICT_HELP)
    max_frames: int = flag(60, "draw a longer sequence on this many evenly spaced frames")


def run_list(f: ListFlags) -> int:
    from forceopt.data.default import resolve_data_root

    ds = open_reader(resolve_data_root(f.data or None), clip_length=f.clip_length, fps=f.fps, strict=f.strict)
    lines = []
    for sid in ds.sequence_ids(f.split):
        w = ds.window(sid)
        lines.append(f"{sid}\t{w.object_name}\t{w.split}\t{w.length}")
    if lines:
        print("\n".join(lines))
    return 0


def run_show(f: ShowFlags) -> int:
    from forceopt.data.default import resolve_data_root
    from forceopt.data.show import ShowConfig, show_sequence

    if not f.sequence:
        raise ForceoptError("--sequence: required (ids: `forceopt data list`)")
    cfg = ShowConfig(force_scale=f.force_scale, max_frames=f.max_frames)  # its values, before any work
    root = resolve_data_root(f.data or None)
    ds = open_reader(root, clip_length=f.clip_length, fps=f.fps, strict=f.strict, sequence=f.sequence)
    out = check_output_dir(out_dir(f.out, "show", f.sequence))  # before any work
    res = show_sequence(ds, f.sequence, out, cfg)
    atomic_write_json(out / "show_config.json", {**dataclasses.asdict(f), "data": str(root), "out": str(out)})
    print(res.sheet)
    print(res.gif)
    return 0


def _usage(parser) -> int:
    parser.print_help(sys.stderr)
    return 2


def register(subparsers) -> None:
    p = subparsers.add_parser("data", help="list, show (and synthesise) DatasetForce sequences",
                              description="List, show (and synthesise) DatasetForce sequences.")
    sub = p.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    p.set_defaults(_handler=lambda ns: _usage(p))  # `forceopt data` alone; subcommands override it
    add_command(sub, "list", ListFlags, run_list, "one sequence id per line (then object, split, frames)")
    add_command(sub, "show", ShowFlags, run_show,
                "contact sheet PNG + GIF of a sequence: keypoints, contact points, ground-truth force arrows")
    try:
        synth = importlib.import_module("forceopt.cli.synth")
    except ModuleNotFoundError as e:  # the generator's CLI not written yet
        if e.name != "forceopt.cli.synth":
            raise
        return
    synth.register_synth(sub)
