"""The object registry: every object forceopt can build by name.

Kinds:
- "standin": procedural STAND-INS for the paper's 8 YCB objects (``standin_<ycb name>``, see
  :mod:`forceopt.objects.standins`) — not the real meshes;
- "novel": pybullet_data meshes held out for few-shot (``novel_<name>``, :mod:`forceopt.objects.novel`);
- the real YCB objects (bare names such as ``048_hammer``) when an ``objects_16k`` folder is given.

Objects are built once per process and cached; treat them (and their meshes) as read-only.
"""

from __future__ import annotations

import difflib
import functools
from pathlib import Path
from typing import Literal

from forceopt.errors import ForceoptError
from forceopt.objects.novel import NOVEL_SPECS, build_novel
from forceopt.objects.rigid import RigidObject
from forceopt.objects.standins import STANDIN_DESIGNS, STANDIN_PREFIX, build_standin
from forceopt.objects.ycb import load_ycb_object
from forceopt.objects.ycb_table import YCB_OBJECTS

ObjectKind = Literal["standin", "novel", "ycb", "all"]
STANDIN_NAMES: tuple[str, ...] = tuple(STANDIN_PREFIX + n for n in STANDIN_DESIGNS)
NOVEL_NAMES: tuple[str, ...] = tuple(NOVEL_SPECS)


def list_objects(kind: ObjectKind = "all") -> list[str]:
    """Names of the buildable objects of a kind ("ycb" lists the real objects, which need a root)."""
    table = {"standin": list(STANDIN_NAMES), "novel": list(NOVEL_NAMES), "ycb": list(YCB_OBJECTS)}
    if kind == "all":
        return table["standin"] + table["novel"]
    if kind not in table:
        raise ForceoptError(f"kind: expected one of {sorted(table) + ['all']}, got {kind!r}")
    return table[kind]


@functools.cache
def _build(name: str) -> RigidObject:
    if name in STANDIN_NAMES:
        return build_standin(name[len(STANDIN_PREFIX):])
    return build_novel(name)


@functools.cache
def _load_ycb(root: str, name: str) -> RigidObject:
    return load_ycb_object(root, name)


def get_object(name: str, objects_root: str | Path | None = None) -> RigidObject:
    """The object called ``name``.

    Args:
        name: a stand-in or novel name (:func:`list_objects`), or a real YCB name (e.g. "048_hammer")
            together with ``objects_root``.
        objects_root: DatasetForce's ``objects_16k`` folder, for the real YCB objects.
    Raises:
        ForceoptError: unknown name (the message lists close matches), or a real YCB object
            requested without ``objects_root``.
    """
    if name in STANDIN_NAMES or name in NOVEL_NAMES:
        return _build(name)
    if objects_root is not None and (Path(objects_root) / name).is_dir():
        return _load_ycb(str(Path(objects_root).resolve()), name)
    if name in YCB_OBJECTS:
        hint = "pass objects_root (the objects_16k folder)" if objects_root is None else \
            f"not found under {objects_root}"
        raise ForceoptError(f"object {name!r}: the real YCB mesh is needed: {hint}; "
                            f"or use the stand-in {STANDIN_PREFIX + name!r}")
    known = list_objects("all") + list(YCB_OBJECTS)
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.4)
    hint = f"did you mean {', '.join(repr(c) for c in close)}?" if close else f"known: {', '.join(known)}"
    raise ForceoptError(f"object {name!r}: unknown; {hint}")
