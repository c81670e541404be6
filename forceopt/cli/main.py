"""``forceopt`` console entry point: subcommands registered by their own modules.

Errors the user can fix (:class:`forceopt.errors.ForceoptError`, missing files) print one line on
stderr and exit with status 2 — no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from forceopt.errors import ForceoptError

# Each module exposes ``register(subparsers)``; listed here, the single place commands are wired.
COMMAND_MODULES = (
    "forceopt.cli.bench",
    "forceopt.cli.data",
    "forceopt.cli.fit",
    "forceopt.cli.annotate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="forceopt",
        description="Infer hand contact points and forces on a known rigid object from video, "
        "by making a physics simulation reproduce the observed motion.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in COMMAND_MODULES:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as e:  # a command module not written yet
            if e.name == mod:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    if not getattr(ns, "_handler", None):
        parser.print_help()
        return 0 if ns.command is None else 2
    try:
        return int(ns._handler(ns) or 0)
    except ForceoptError as e:
        print(f"forceopt: error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"forceopt: error: file not found: {e.filename or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("forceopt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
