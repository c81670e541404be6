"""The embedded default dataset: with no ``--data``, commands use the synthetic demo dataset.

It is generated on first use by ``forceopt.data.synth.generate(preset="demo", seed=0, out=...)``
into ``$FORCEOPT_CACHE/demo-v2-seed0`` (``$FORCEOPT_CACHE`` defaults to ``~/.cache/forceopt``), so a
fresh clone needs no download or manual step. The build is atomic and safe under concurrency: an
exclusive file lock (``filelock``) next to the target serialises builders, the generator writes
into a temporary directory beside the target, and a single ``os.rename`` publishes it complete. A
process that waited on the lock finds the finished dataset and does not build it again. Bump
``DEMO_NAME`` when the generator's output changes so that stale caches are not reused.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from forceopt.errors import ForceoptError

CACHE_ENV = "FORCEOPT_CACHE"
DEMO_NAME = "demo-v2-seed0"  # v2: forces held in the body frame (the generator's default); v1: world frame
COMPLETE_MARKER = ".forceopt-complete"


def cache_dir() -> Path:
    """``$FORCEOPT_CACHE`` or ``~/.cache/forceopt``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "forceopt"


def default_data_root() -> Path:
    """The demo dataset's root, generating it on first use (see the module docstring)."""
    return ensure_dataset(cache_dir() / DEMO_NAME, _generate_demo)


def resolve_data_root(data: str | Path | None) -> Path:
    """The dataset a command runs on: ``data`` when given (it must hold ``annotations/``), else the
    embedded demo dataset."""
    if data is None or str(data) == "":
        return default_data_root()
    root = Path(data).expanduser()
    if not (root / "annotations").is_dir():
        what = "does not exist" if not root.exists() else "is not a DatasetForce dataset (no annotations/)"
        raise ForceoptError(f"--data: {root} {what}")
    return root


def ensure_dataset(target: Path, build: Callable[[Path], object]) -> Path:
    """Make sure a complete dataset exists at ``target``, calling ``build(out)`` at most once across
    concurrent processes; ``out`` is a fresh, not yet existing directory beside ``target``.

    Returns:
        ``target``. An exception in ``build`` leaves no partial dataset behind (and is re-raised).
    """
    target = Path(target)
    if (target / COMPLETE_MARKER).is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    from filelock import FileLock

    with FileLock(target.parent / f".{target.name}.lock"):  # the OS releases it if this process dies
        if (target / COMPLETE_MARKER).is_file():  # built by another process while we waited
            return target
        work = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
        try:
            out = work / "dataset"
            build(out)
            if not (out / "annotations").is_dir():
                raise ForceoptError(f"default dataset: the generator wrote no annotations/ into {out}")
            (out / COMPLETE_MARKER).write_text("")
            if target.exists():  # a leftover without the marker (e.g. an older, interrupted layout)
                shutil.rmtree(target)
            os.rename(out, target)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return target


def _generate_demo(out: Path) -> None:
    try:
        from forceopt.data.synth import generate
    except ImportError as e:
        raise ForceoptError(f"no default dataset: the synthetic generator is not available ({e}); "
                            "pass --data DIR") from None
    print(f"forceopt: generating the demo dataset (first use) into {out.parent.parent}", file=sys.stderr)
    with _stdout_to_stderr():
        generate(preset="demo", seed=0, out=out)


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 to stderr for a while: a command's stdout is its data (e.g. one id per
    line), and PyBullet's C code prints banners straight to fd 1 when the generator connects."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
