"""Deterministic, atomic file output and checked JSON input, shared by the dataset writer and readers.

Every file is written to a temporary file in its destination directory and then ``os.replace``-d into
place, so a reader never sees a half-written file and a crash leaves the old file intact. The temporary
file is hidden and named after the writer's host and process (``.<name>.tmp-<host>-<pid>-<random>``), so
a later run can delete what killed writers left behind, and only that (:func:`clean_stale_temps`). Output is
byte-deterministic for the same input: JSON with sorted keys and ``repr`` floats (shortest exact
round-trip form), NPZ archives with a fixed member date, no "now" anywhere.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import socket
import tempfile
import uuid
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from forceopt.errors import ForceoptError

# zipfile's smallest representable date; np.savez stamps members with the current time instead.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
TMP_MARK = ".tmp-"  # in every temporary file's name: .<name>.tmp-<host>-<pid>-<random>


def temp_path(path: str | Path) -> Path:
    """A fresh hidden temporary sibling of ``path``, named after this host and process (see
    :func:`clean_stale_temps`)."""
    path = Path(path)
    return path.with_name(f".{path.name}{TMP_MARK}{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same directory, fsync, ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        with open(tmp, "xb") as f:  # exclusive: never another writer's file
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # whatever the umask: dataset files are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` as UTF-8, atomically (:func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def clean_stale_temps(folder: str | Path) -> int:
    """Delete the temporary files in ``folder`` (not below it) that writers on this host left when
    they died (killed mid-write); returns how many. Files of live processes, of other hosts (a shared
    folder) or not named by :func:`temp_path` are kept."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    host = socket.gethostname()
    removed = 0
    for p in folder.glob(f".*{TMP_MARK}*"):
        writer = p.name.split(TMP_MARK, 1)[1].rpartition("-")[0]  # <host>-<pid> (a host may hold "-")
        h, _, pid = writer.rpartition("-")
        if h == host and pid.isdigit() and not _pid_alive(int(pid)):
            p.unlink(missing_ok=True)
            removed += 1
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def json_bytes(obj) -> bytes:
    """Canonical JSON encoding: sorted keys, 1-space indent, repr floats, UTF-8, trailing newline.

    NaN/inf are rejected (they are not JSON); callers write missing values as ``null``.
    """
    try:
        text = json.dumps(obj, sort_keys=True, indent=1, ensure_ascii=False, allow_nan=False)
    except ValueError as e:
        raise ForceoptError(f"cannot encode JSON: {e}") from None
    return (text + "\n").encode("utf-8")


def atomic_write_json(path: str | Path, obj) -> None:
    """Write ``obj`` as canonical JSON (see :func:`json_bytes`), atomically."""
    atomic_write_bytes(path, json_bytes(obj))


class _DuplicateKey(Exception):
    pass


def _unique_keys(pairs: list[tuple[str, object]]) -> dict:
    """object_pairs_hook: a key twice in one object (a time stamp listed twice) is an error, not
    silently the last entry (``json.load``'s default)."""
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        raise _DuplicateKey(next(k for k, _ in pairs if k in seen or seen.add(k)))
    return out


def read_json(path: str | Path, what: str = "annotation file"):
    """Parse a JSON file; a missing file or malformed JSON is a :class:`ForceoptError` naming the file
    (and, for malformed JSON, the line, column and character offset of the error; for a key that occurs
    twice in one object, the key: ``json`` would keep only the last entry)."""
    path = Path(path)
    if not path.is_file():
        raise ForceoptError(f"missing {what}: {path}")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f, object_pairs_hook=_unique_keys)
    except _DuplicateKey as e:
        raise ForceoptError(f"malformed JSON in {path}: key {e.args[0]!r} occurs twice in one object "
                            "(a time stamp listed twice?); only one entry would be read") from None
    except json.JSONDecodeError as e:
        raise ForceoptError(
            f"malformed JSON in {path}: {e.msg} at line {e.lineno} column {e.colno} (char {e.pos})"
        ) from None
    except UnicodeDecodeError as e:
        raise ForceoptError(f"malformed JSON in {path}: not UTF-8 text ({e.reason} at byte {e.start})") from None


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """An uncompressed ``.npz`` archive of ``arrays`` (members in sorted key order, fixed dates), readable
    by ``np.load``. Hand-written because ``np.savez`` stamps each member with the current time."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, mode="w", compression=zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=_ZIP_EPOCH)
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def read_npz(path: str | Path, what: str = "array archive") -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` file into memory (no pickles); errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise ForceoptError(f"missing {what}: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile) as e:
        raise ForceoptError(f"unreadable {what} {path}: {e}") from None


def check_output_dir(path: str | Path, owned: frozenset[str] | None = None, try_write: bool = False) -> Path:
    """Check, before any work, that ``path`` can become an output folder; returns it.

    It must be an existing folder or creatable (its nearest existing ancestor a writable folder), and,
    with ``owned``, hold no file outside those names (a folder of earlier outputs is fine; a folder of
    the user's own files is not replaced). ``try_write``: also create and delete a hidden file there, which
    catches what the permission bits do not tell (root in a read-only or immutable folder). Raises
    ForceoptError naming the path and the problem. Nothing is left behind."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ForceoptError(f"output folder {path}: exists and is not a folder")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ForceoptError(f"output folder {path}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ForceoptError(f"output folder {path}: {probe} is not writable")
    if try_write:
        try:
            fd, name = tempfile.mkstemp(prefix=f".probe{TMP_MARK}", dir=probe)
            os.close(fd)
            os.unlink(name)
        except OSError as e:
            raise ForceoptError(f"output folder {path}: cannot write in {probe} ({e.strerror or e})") \
                from None
    if owned is not None and path.is_dir():
        foreign = sorted(p.name for p in path.iterdir() if p.name not in owned and not p.name.startswith("."))
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise ForceoptError(f"output folder {path}: holds files this command did not write ({shown}); "
                                "choose an empty folder or a previous output folder")
    return path


def write_dir_atomically(path: str | Path, files: Mapping[str, bytes], owned: frozenset[str]) -> Path:
    """Publish ``files`` (name -> bytes) as the whole content of folder ``path``, as one set.

    The set is written into a hidden sibling folder (fsynced), then swapped in by two renames; the
    previous folder (only ``owned`` names allowed, :func:`check_output_dir`) is then deleted. A reader
    sees the old set or the new one, never a mix (e.g. a new pseudo-label beside an old plot), and a
    name absent from ``files`` (a failed refit's pseudo-label) disappears with the old set. A crash
    between the two renames leaves the hidden folders, which the next call removes."""
    import shutil

    path = Path(path)
    check_output_dir(path, owned)
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.swap-*"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.swap-new-", dir=path.parent))
    old = None
    try:
        for name, data in files.items():
            with open(tmp / name, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp / name, 0o644)
        os.chmod(tmp, 0o755)
        if path.exists():
            old = path.parent / f".{path.name}.swap-old-{os.getpid()}"
            os.rename(path, old)
        os.rename(tmp, path)
    except BaseException:
        if old is not None and not path.exists():
            os.rename(old, path)  # put the previous set back
            old = None
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return path


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str, hint: str):
    """An exclusive, non-blocking lock on ``<folder>/.lock`` (created, with the folder) for as long as the
    block runs; the OS releases it when the process dies, so a killed run never leaves it stuck. A
    second holder is refused with a one-line ForceoptError naming ``what``, the holder's pid (from
    ``<folder>/.lock.pid``) and ``hint`` (what to do instead)."""
    from filelock import FileLock, Timeout

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = FileLock(folder / ".lock", timeout=0)
    try:
        lock.acquire()
    except Timeout:
        try:
            holder = (folder / ".lock.pid").read_text(errors="replace").strip() or "?"
        except OSError:
            holder = "?"
        raise ForceoptError(f"{what} {folder}: another run is using it (pid {holder}); {hint}") from None
    try:
        (folder / ".lock.pid").write_text(f"{os.getpid()}\n")
        yield folder
    finally:
        lock.release()
