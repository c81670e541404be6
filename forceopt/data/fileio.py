"""Deterministic, atomic file output and checked JSON input, shared by the dataset writer and readers.

Every file is written to a temporary file in its destination directory and then ``os.replace``-d into
place, so a reader never sees a half-written file and a crash leaves the old file intact. Output is
byte-deterministic for the same input: JSON with sorted keys and ``repr`` floats (shortest exact
round-trip form), NPZ archives with a fixed member date, no "now" anywhere.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from forceopt.errors import ForceoptError

# zipfile's smallest representable date; np.savez stamps members with the current time instead.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same directory, fsync, ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; dataset files are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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


def read_json(path: str | Path, what: str = "annotation file"):
    """Parse a JSON file; a missing file or malformed JSON is a :class:`ForceoptError` naming the file
    (and, for malformed JSON, the line, column and character offset of the error)."""
    path = Path(path)
    if not path.is_file():
        raise ForceoptError(f"missing {what}: {path}")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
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
