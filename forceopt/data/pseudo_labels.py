"""Pseudo-ground-truth force files in the authors' format (the L_force baseline's labels).

A file maps the clip's frame times joined by ``"__"`` to the forces of its transitions::

    {"t0__t1__...__t9": [[[fx, fy, fz] x 5] x 9]}

i.e. for a clip of L timestamps, (L-1, 5, 3) world-frame forces in N (one per frame transition, the
same convention as ``Sequence.gt_forces``). Times are the dataset's ``str(datetime)`` strings.

Beside a merged file ``X.json``, ``X.verdicts.json`` maps the same keys to the fit's verdict (``ok`` /
``suspect``; :mod:`forceopt.fit.verdict`), so that a consumer can keep the trusted labels only.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from forceopt.conventions import N_CONTACTS
from forceopt.data.fileio import atomic_write_bytes, json_bytes, read_json
from forceopt.errors import ForceoptError

SEPARATOR = "__"


def write_pseudo_labels(path: str | Path, labels: Mapping[tuple[str, ...], np.ndarray]) -> None:
    """Write ``{timestamps: forces (L-1, 5, 3) N world}`` atomically in the authors' format.

    Raises ForceoptError for a timestamp containing the separator, a wrong shape or non-finite forces.
    """
    atomic_write_bytes(path, pseudo_label_bytes(labels, path))


def pseudo_label_bytes(labels: Mapping[tuple[str, ...], np.ndarray], path: str | Path = "") -> bytes:
    """The file :func:`write_pseudo_labels` writes, as bytes (``path`` only names it in errors)."""
    out = {}
    for times, forces in labels.items():
        times = tuple(times)
        f = np.asarray(forces, dtype=float)
        tag = f"pseudo labels {path}: clip {times[0] if times else '()'}"
        if len(times) < 2 or any(SEPARATOR in t for t in times):
            raise ForceoptError(f"{tag}: needs >= 2 timestamps without {SEPARATOR!r}")
        if f.shape != (len(times) - 1, N_CONTACTS, 3):
            raise ForceoptError(f"{tag}: forces must have shape ({len(times) - 1}, {N_CONTACTS}, 3), got {f.shape}")
        if not np.isfinite(f).all():
            raise ForceoptError(f"{tag}: non-finite forces")
        out[SEPARATOR.join(times)] = f.tolist()
    return json_bytes(out)


def read_pseudo_labels(path: str | Path) -> dict[tuple[str, ...], np.ndarray]:
    """Read a pseudo-label file: {timestamps (L,): forces (L-1, 5, 3) N world}; errors name the file."""
    data = read_json(path, "pseudo-label file")
    if not isinstance(data, dict):
        raise ForceoptError(f"{path}: expected {{\"t0__...__tL\": forces}} at the top level")
    out = {}
    for key, value in data.items():
        times = tuple(key.split(SEPARATOR))
        try:
            f = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ForceoptError(f"{path}: clip {times[0]}: forces are not a numeric array") from None
        if len(times) < 2 or f.shape != (len(times) - 1, N_CONTACTS, 3):
            raise ForceoptError(f"{path}: clip {times[0]}: {len(times)} times need forces of shape "
                                f"({len(times) - 1}, {N_CONTACTS}, 3), got {f.shape}")
        if not np.isfinite(f).all():
            raise ForceoptError(f"{path}: clip {times[0]}: non-finite forces")
        out[times] = f
    return out


VERDICTS_SUFFIX = ".verdicts.json"


def verdicts_path(path: str | Path) -> Path:
    """Where the verdicts of the pseudo-label file ``path`` live (``X.json`` → ``X.verdicts.json``)."""
    path = Path(path)
    return path.with_name(path.stem + VERDICTS_SUFFIX)


def write_pseudo_label_verdicts(path: str | Path, verdicts: Mapping[str, str]) -> None:
    """Write ``{clip key: verdict}`` beside the pseudo-label file ``path``, atomically."""
    atomic_write_bytes(verdicts_path(path), json_bytes(dict(verdicts)))


def read_pseudo_label_verdicts(path: str | Path) -> dict[tuple[str, ...], str] | None:
    """The verdicts beside the pseudo-label file ``path`` keyed like :func:`read_pseudo_labels`, or None
    when there is no such file (labels made by hand or by an older forceopt)."""
    vp = verdicts_path(path)
    if not vp.is_file():
        return None
    data = read_json(vp, "pseudo-label verdicts")
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise ForceoptError(f"{vp}: expected {{\"t0__...__tL\": verdict}} with string verdicts")
    return {tuple(k.split(SEPARATOR)): v for k, v in data.items()}
