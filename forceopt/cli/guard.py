"""What every command-line entry point of the project (``forceopt``, ``python -m learn.*``) does with an
error the user can act on: one line on stderr, a fixed exit status, no traceback.

- :class:`ForceoptError` (bad input or an unusable result), an ``OSError`` on a path (missing, not
  writable, read-only file system, disk full, a file where a folder should be) and a bad flag: exit 2;
- Ctrl-C (``KeyboardInterrupt``): exit 130, the shell's status for SIGINT;
- a closed stdout (``... | head``): exit 141 quietly, the shell's status for SIGPIPE.

Anything else is a bug and keeps its traceback. Only the entry points catch; library code raises.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from forceopt.errors import ForceoptError

EXIT_USER = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a tool whose reader went away


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors (its default prints the whole usage block first)."""

    def error(self, message):
        self.exit(EXIT_USER, f"{self.prog}: error: {message} (see --help)\n")


def os_error_line(e: OSError) -> str:
    """``strerror: filename`` (the errno's words and the path it concerns), or the exception's text."""
    what = e.strerror or str(e)
    where = f": {e.filename}" if e.filename else ""
    return f"{what}{where}"


def quiet_broken_pipe() -> int:
    # Python would report the failed flush of sys.stdout at exit: point it at /dev/null first.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, AttributeError, ValueError):
        pass
    return EXIT_PIPE


def run_guarded(prog: str, body: Callable[[], int | None], interrupted: str = "interrupted") -> int:
    """Run ``body`` and turn the errors a user can act on into one line ``<prog>: error: ...`` on stderr
    and an exit status (module docstring). ``interrupted``: the line printed after Ctrl-C (say what is
    left behind and how to go on)."""
    try:
        code = int(body() or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below
        return code
    except BrokenPipeError:
        return quiet_broken_pipe()
    except ForceoptError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USER
    except FileNotFoundError as e:
        print(f"{prog}: error: file not found: {e.filename or e}", file=sys.stderr)
        return EXIT_USER
    except OSError as e:  # permissions, a read-only file system, a file in place of a folder, disk full, ...
        print(f"{prog}: error: {os_error_line(e)}", file=sys.stderr)
        return EXIT_USER
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
