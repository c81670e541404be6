"""``forceopt`` console entry point: subcommands registered by their own modules.

Errors the user can fix (:class:`forceopt.errors.ForceoptError`, a bad flag, an OS error on a path:
missing, not writable, a file where a folder should be, disk full) print one line on stderr and exit
with status 2 — no traceback; Ctrl-C exits 130 with one line. A closed stdout (``forceopt data list |
head``) ends quietly with the shell's SIGPIPE status, 141 (:mod:`forceopt.cli.guard`, shared with
``learn``'s commands). From the console script, C libraries' own prints (PyBullet's
``pybullet build time`` banner and ``argv[0]=`` line) go to stderr, so stdout carries only the
command's output (``--json``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from forceopt.cli.guard import EXIT_USER, OneLineParser, run_guarded

# Each module exposes ``register(subparsers)``; listed here, the single place commands are wired.
COMMAND_MODULES = (
    "forceopt.cli.bench",
    "forceopt.cli.data",
    "forceopt.cli.fit",
    "forceopt.cli.annotate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="forceopt",
        description="Infer hand contact points and forces on a known rigid object from video, "
        "by making a physics simulation reproduce the observed motion.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")  # subparsers inherit OneLineParser
    for mod in COMMAND_MODULES:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as e:  # a command module not written yet
            if e.name == mod:
                continue
            raise
        module.register(sub)
    return parser


def _stdout_to_python_only() -> None:
    """Point fd 1 at stderr and give Python's ``sys.stdout`` a private copy of the real stdout.

    Compiled libraries print with C's printf on fd 1 (PyBullet: its build banner on import, argv[0]=
    on connect); they cannot be told not to, and forceopt.sim owns those imports. After this only
    Python's ``print`` reaches the real stdout. Child processes inherit fd 1 = stderr, which is right
    for workers (they never write results to stdout)."""
    try:
        sys.stdout.flush()
        real = os.dup(1)
        os.dup2(2, 1)
    except (OSError, AttributeError, ValueError):  # no real fd 1 (embedded, captured): nothing to guard
        return
    sys.stdout = os.fdopen(real, "w", buffering=1, encoding=sys.stdout.encoding or "utf-8",
                           errors="backslashreplace")


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")  # the commands write plots to files, never to a window
    if argv is None:  # the console script (not an in-process call, whose caller owns stdout)
        _stdout_to_python_only()

    def body() -> int:
        parser = build_parser()
        ns = parser.parse_args(argv)
        if not getattr(ns, "_handler", None):
            parser.print_help()
            return 0 if ns.command is None else EXIT_USER
        return int(ns._handler(ns) or 0)

    return run_guarded("forceopt", body)


if __name__ == "__main__":
    sys.exit(main())
