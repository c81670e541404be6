"""Dataclass-driven command-line flags: each command is a dataclass of flags plus a ``run`` function.

A field becomes ``--field-name``; its type gives the parser (bool → store_true, ``Literal``/choices
from ``metadata["choices"]``), ``metadata["help"]`` the help text. The resolved dataclass is what the
command runs with and what it saves next to its outputs.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Callable
from pathlib import Path

from forceopt.configflags import add_flags, base_type, scalar_parser


def flag(default, help: str, choices=None, positional: bool = False):
    """A dataclass field that carries its CLI help (and optional choices)."""
    md = {"help": help}
    if choices is not None:
        md["choices"] = tuple(choices)
    if positional:
        md["positional"] = True
    return dataclasses.field(default=default, metadata=md)


def add_dataclass_args(parser: argparse.ArgumentParser, cls) -> None:
    """Add one flag per field of dataclass ``cls`` to ``parser``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        base = base_type(tp)
        help_ = f.metadata.get("help", "")
        choices = f.metadata.get("choices")
        if typing.get_origin(tp) is typing.Literal:
            choices = typing.get_args(tp)
        name = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else None
        if base is bool:
            parser.add_argument(name, dest=f.name, action="store_true", default=default, help=help_)
            continue
        conv = scalar_parser(base)
        kw = {"dest": f.name, "type": conv, "default": default, "choices": choices}
        if default is not None and default != "":
            help_ = f"{help_} (default: {default})"
        parser.add_argument(name, help=help_, **kw)


def dataclass_from_args(cls, ns: argparse.Namespace):
    """Instantiate ``cls`` from the parsed namespace (only its own fields)."""
    return cls(**{f.name: getattr(ns, f.name) for f in dataclasses.fields(cls)})


def add_command(subparsers, name: str, cls, run: Callable | None, help: str) -> argparse.ArgumentParser:
    """Register ``forceopt ... name`` running ``run(cls(**flags)) -> int`` (exit code); ``run`` None: the
    caller sets the handler (a command that also takes config flags, :func:`add_config_flags`)."""
    p = subparsers.add_parser(name, help=help, description=help)
    add_dataclass_args(p, cls)
    if run is not None:
        p.set_defaults(_handler=lambda ns: run(dataclass_from_args(cls, ns)))
    return p


class _HelpAll(argparse.Action):
    """``--help-all``: the help with every config flag, the hidden ones included."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        for action in parser._actions:
            if hasattr(action, "full_help"):
                action.help = action.full_help
        parser.print_help()
        parser.exit()


def add_config_flags(parser: argparse.ArgumentParser, flags, first: tuple[str, ...], title: str) -> None:
    """Add a config's generated flags (:mod:`forceopt.configflags`) as one group: ``--help`` shows the
    fields named in ``first`` (field paths joined by dots), ``--help-all`` every one; all parse alike."""
    flags = list(flags)
    hidden = [f for f in flags if ".".join(f.path) not in first]
    group = parser.add_argument_group(title, f"{len(flags) - len(hidden)} shown; {len(hidden)} more with --help-all")
    add_flags(group, flags)
    by_dest = {f.dest for f in hidden}
    for action in group._group_actions:
        if action.dest in by_dest:
            action.full_help, action.help = action.help, argparse.SUPPRESS
    parser.add_argument("--help-all", action=_HelpAll, help="show every setting's flag and exit")


def open_reader(root, *, clip_length: int = 10, fps: int | None = None, strict: bool = False,
                sequence: str | None = None):
    """The DatasetForce reader every command uses; reports on stderr how many clip windows it dropped
    for spanning two clip indices (``strict`` refuses them instead), and the clips' time stamps
    (:mod:`forceopt.data.timing`): for the whole dataset, how many clips ``load`` will refuse as not
    evenly spaced and how many jitter; with ``sequence`` (a single-sequence command) only whether that
    one jitters (its refusal is the command's one error line)."""
    import sys

    from forceopt.data.datasetforce import DatasetForce
    from forceopt.data.timing import JITTER_TOLERANCE, UNEVEN_TOLERANCE

    if fps is not None and fps <= 0:  # 0 used to mean "not given" here, silently
        from forceopt.errors import ForceoptError

        raise ForceoptError(f"--fps: must be a positive frame rate, got {fps}")
    ds = DatasetForce(root, clip_length=clip_length, fps=fps, strict=strict)
    if ds.n_dropped_spanning:
        print(f"forceopt: dropped {ds.n_dropped_spanning} clip window(s) spanning two clip indices "
              "(--strict refuses them)", file=sys.stderr)
    if sequence is None:
        uneven, jittery = ds.uneven_sequences(), ds.jittery_sequences()
        if uneven:
            print(f"forceopt: {len(uneven)} clip(s) have time stamps that are not evenly spaced (a dropped "
                  f"frame, a duplicate or an interval off the median by more than {UNEVEN_TOLERANCE:.0%}) "
                  f"and are refused (first: {uneven[0]})", file=sys.stderr)
        if jittery:
            worst = max(jittery, key=ds.time_jitter)
            print(f"forceopt: warning: {len(jittery)} clip(s) have time stamps that jitter by more than "
                  f"{JITTER_TOLERANCE:.0%} of the median interval (worst: {worst}, "
                  f"{ds.time_jitter(worst):.1%}); they are fitted as evenly spaced", file=sys.stderr)
    elif sequence in ds.sequence_ids() and ds.time_stamp_problem(sequence) is None \
            and ds.time_jitter(sequence) > JITTER_TOLERANCE:
        print(f"forceopt: warning: {sequence}: time stamps jitter by up to {ds.time_jitter(sequence):.1%} of "
              "the median interval; fitted as evenly spaced", file=sys.stderr)
    return ds


RUNS_ROOT = Path("runs")  # every command's outputs default under ./runs/<command>/


def out_dir(given: str | Path | None, command: str, *parts: str) -> Path:
    """The output folder of a command: ``--out`` when given, else ``runs/<command>/<parts...>`` under the
    working directory (parts such as a sequence id or split made file-name safe). The one place the
    default layout is decided; callers still check it (``check_output_dir``) before any work."""
    if given:
        return Path(given)
    from forceopt.fit.batch_store import safe_name

    return RUNS_ROOT.joinpath(command, *(safe_name(p) for p in parts))


OUT_HELP = "output directory (default: {})"


FPS_HELP = "frame rate of the annotation files to read, when the dataset holds several"
STRICT_HELP = "refuse clip windows spanning two clip indices (default: drop them, with a count)"
