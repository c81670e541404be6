"""Command-line flags generated from config dataclasses: each field one flag, declared once.

A field of a (possibly nested) frozen config dataclass becomes ``--field-name``:
    - its type gives the parser: ``bool`` → ``--x/--no-x``; ``int``; ``float`` (finite); ``str``;
      ``X | None`` also takes ``none``; ``tuple[...]`` takes comma-separated items;
    - ``metadata["choices"]`` (:func:`setting`) gives argparse's ``choices``;
    - the help is the field's entry in its class docstring's ``Attributes:`` / ``Args:`` section
      (first sentence), so the docstring stays the one description;
    - the default shown is the field's value in the defaults instance (a preset's config, or the class's).
Flags the user leaves out are absent from the parse (``argparse.SUPPRESS``), so :func:`apply` changes only
what was given: a preset's value survives a flag left out, and ``--lr 0`` is 0. A field may rename its flag
(``metadata["flag"]``) where two sections share a name or an older flag name is kept.

The same path reads a ``--config FILE.toml|json`` (a nested mapping of the same fields) and a run folder's
saved config: :func:`apply_mapping`.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import json
import math
import re
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from forceopt.errors import ForceoptError

Path_ = tuple[str, ...]


def setting(default=dataclasses.MISSING, *, choices: Iterable | type[enum.Enum] | None = None,
            flag: str | None = None, default_factory=dataclasses.MISSING) -> Any:
    """A dataclass field with its CLI metadata: ``choices`` (values, or an Enum whose values are the
    choices), ``flag`` (the flag's name without ``--``, where the field's own name would collide)."""
    md = {}
    if choices is not None:
        md["choices"] = tuple(c.value for c in choices) if isinstance(choices, type) else tuple(choices)
    if flag is not None:
        md["flag"] = flag
    return dataclasses.field(default=default, default_factory=default_factory, metadata=md)


@dataclass(frozen=True)
class Flag:
    """One generated flag: ``path`` of the field from the root config (e.g. ("loss", "kp")), ``name``
    (without ``--``), the field's ``type`` annotation, ``choices``, ``help`` and ``default`` (its value
    in the defaults instance)."""

    path: Path_
    name: str
    type: Any
    choices: tuple | None
    help: str
    default: Any

    @property
    def dest(self) -> str:
        return _DEST + ".".join(self.path)


_DEST = "cfg:"  # the namespace prefix of config flags: a command's own flags never start with it


_ENTRY = re.compile(r"^(\s+)([A-Za-z_][\w]*(?:\s*,\s*[A-Za-z_][\w]*)*):\s?(.*)$")


def docstring_help(cls) -> dict[str, str]:
    """Field name -> the first sentence of its entry in ``cls``'s docstring ``Attributes:``/``Args:``
    section (several names may share one entry: ``a, b: ...``). Missing entries are absent."""
    doc = cls.__doc__ or ""
    lines = doc.expandtabs().splitlines()
    out: dict[str, str] = {}
    in_section, indent, names, text = False, None, [], []

    def flush():
        if names:
            sentence = _first_sentence(_plain(" ".join(text).strip()))
            for n in names:
                out[n] = sentence

    for line in lines:
        stripped = line.strip()
        if stripped in ("Attributes:", "Args:", "Fields:"):
            flush()
            in_section, indent, names, text = True, None, [], []
            continue
        if not in_section:
            continue
        if not stripped:
            continue
        lead = len(line) - len(line.lstrip())
        m = _ENTRY.match(line)
        if m and (indent is None or lead == indent):
            flush()
            indent = lead
            names, text = [n.strip() for n in m.group(2).split(",")], [m.group(3)]
        elif indent is not None and lead > indent:
            text.append(stripped)
        else:  # dedent: the section ended
            flush()
            in_section, names, text = False, [], []
    flush()
    return out


def _plain(text: str) -> str:
    """reST markup out of a docstring's text: ``x`` -> x, :mod:`~a.b` -> b (or a.b without ~)."""
    text = re.sub(r":\w+:`~[\w.]*?\.?(\w+)`", r"\1", text)
    text = re.sub(r":\w+:`([^`]+)`", r"\1", text)
    return text.replace("``", "")


def _first_sentence(text: str) -> str:
    """Up to the first '. ' or '; ' outside parentheses (the short help of a longer entry)."""
    depth = 0
    for i, ch in enumerate(text):
        depth += (ch in "([") - (ch in ")]")
        if depth == 0 and ch in ".;" and (i + 1 == len(text) or text[i + 1] == " ") and text[i - 1:i + 1] != "e.":
            return text[:i]
    return text.rstrip(" .;")


def _is_config(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _optional(tp) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0], len(args) < len(typing.get_args(tp))
    return tp, False


def base_type(tp):
    """The value type of annotation ``tp``: ``X | None`` -> X, ``Literal["a", "b"]`` -> str."""
    base, _ = _optional(tp)
    return type(typing.get_args(base)[0]) if typing.get_origin(base) is typing.Literal else base


def field_flags(cls, defaults=None) -> list[Flag]:
    """Every leaf field of config dataclass ``cls`` (nested configs walked) as a :class:`Flag`, in
    declaration order; ``defaults``: an instance of ``cls`` whose values are the defaults (default:
    ``cls()``)."""
    defaults = cls() if defaults is None else defaults
    flags: list[Flag] = []

    def walk(c, inst, prefix: Path_):
        hints, helps = typing.get_type_hints(c), docstring_help(c)
        for f in dataclasses.fields(c):
            path = prefix + (f.name,)
            if not f.init:
                continue
            tp = hints[f.name]
            if _is_config(tp):
                walk(tp, getattr(inst, f.name), path)
                continue
            name = f.metadata.get("flag", f.name.replace("_", "-"))
            choices = f.metadata.get("choices")
            base, _ = _optional(tp)
            if typing.get_origin(base) is typing.Literal:
                choices = typing.get_args(base)
            flags.append(Flag(path, name, tp, choices, helps.get(f.name, ""), getattr(inst, f.name)))

    walk(cls, defaults, ())
    seen: dict[str, Path_] = {}
    for fl in flags:
        if fl.name in seen:
            raise TypeError(f"flag --{fl.name} names both {'.'.join(seen[fl.name])} and {'.'.join(fl.path)}: "
                            "rename one with setting(flag=...)")
        seen[fl.name] = fl.path
    return flags


def finite_float(text: str) -> float:
    """argparse type: a finite float (``inf``/``nan`` would pass ``float`` and fail only at the end)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def scalar_parser(tp):
    """The text -> value converter of a scalar type (finite floats only; bool from true/false)."""
    if tp is bool:
        return _parse_bool
    return {int: int, float: finite_float, Path: Path}.get(tp, str)


def _parse_bool(text: str) -> bool:
    t = str(text).strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean (true/false)")


def value_parser(tp):
    """The text -> value converter of annotation ``tp`` (what a flag and a config file's string use)."""
    base, optional = base_type(tp), _optional(tp)[1]
    if typing.get_origin(base) is tuple:
        args = typing.get_args(base)
        item = scalar_parser(args[0] if args else str)

        def parse_tuple(text: str):
            return tuple(item(t.strip()) for t in str(text).split(",") if t.strip())
        conv = parse_tuple
    else:
        conv = scalar_parser(base)
    if not optional:
        return conv

    def parse_optional(text: str):
        return None if str(text).strip().lower() == "none" else conv(text)
    parse_optional.__name__ = getattr(conv, "__name__", "value")
    return parse_optional


def _show(value) -> str:
    if isinstance(value, tuple):
        return ",".join(map(str, value)) or "''"
    return str(value)


def _metavar(tp) -> str:
    base = base_type(tp)
    if typing.get_origin(base) is tuple:
        return "A,B"
    return {int: "N", float: "X", Path: "PATH"}.get(base, "TEXT")


def add_flags(parser: argparse.ArgumentParser | argparse._ArgumentGroup, flags: Iterable[Flag]) -> None:
    """Add each flag to ``parser`` (or an argument group); a flag left out is absent from the namespace.
    The help ends with the default unless the docstring's entry already states it."""
    for fl in flags:
        base = base_type(fl.type)
        named = "default" in fl.help.lower() and _show(fl.default) in fl.help
        help_ = fl.help if named else f"{fl.help} (default: {_show(fl.default)})".lstrip()
        if base is bool:
            parser.add_argument("--" + fl.name, dest=fl.dest, action=argparse.BooleanOptionalAction,
                                default=argparse.SUPPRESS, help=help_)
            continue
        conv = value_parser(fl.type)
        choices = fl.choices
        if choices is not None and conv in (int, finite_float):
            choices = tuple(conv(str(c)) for c in choices)
        parser.add_argument("--" + fl.name, dest=fl.dest, type=conv, choices=choices, default=argparse.SUPPRESS,
                            metavar=None if choices else _metavar(fl.type), help=help_)


def given(ns: argparse.Namespace) -> dict[Path_, Any]:
    """The values of the config flags the user gave (:attr:`Flag.dest` names them), by field path."""
    return {tuple(dest[len(_DEST):].split(".")): value for dest, value in vars(ns).items() if dest.startswith(_DEST)}


def apply(config, values: Mapping[Path_, Any]):
    """``config`` with the fields at ``values``' paths replaced (nested dataclasses rebuilt, so each
    config's own checks run on its new values)."""
    by_head: dict[str, dict] = {}
    direct = {}
    for path, value in values.items():
        if len(path) == 1:
            direct[path[0]] = value
        else:
            by_head.setdefault(path[0], {})[path[1:]] = value
    for head, sub in by_head.items():
        direct[head] = apply(getattr(config, head), sub)
    return dataclasses.replace(config, **direct) if direct else config


def mapping_values(cls, mapping: Mapping, where: str, prefix: Path_ = ()) -> dict[Path_, Any]:
    """Field path -> value of a nested mapping (a config file's or a run folder's saved config) over
    config class ``cls``; an unknown key raises ForceoptError naming ``where`` and the key. Values are
    converted to the field's type (lists → tuples; strings parsed as a flag's text would be)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out: dict[Path_, Any] = {}
    for key, value in mapping.items():
        if key not in fields:
            raise ForceoptError(f"{where}: unknown setting {'.'.join(prefix + (key,))!r}; valid: "
                                f"{', '.join(sorted(fields))}")
        tp = hints[key]
        if _is_config(tp):
            if not isinstance(value, Mapping):
                raise ForceoptError(f"{where}: {'.'.join(prefix + (key,))} must be a table of settings")
            out.update(mapping_values(tp, value, where, prefix + (key,)))
            continue
        out[prefix + (key,)] = _coerce(tp, value, where, prefix + (key,))
    return out


def _coerce(tp, value, where: str, path: Path_):
    base, optional = _optional(tp)
    if value is None:
        if optional:
            return None
        raise ForceoptError(f"{where}: {'.'.join(path)} must not be empty")
    try:
        if isinstance(value, str):
            return value_parser(tp)(value)
        if typing.get_origin(base) is tuple and isinstance(value, (list, tuple)):
            args = typing.get_args(base)
            item = args[0] if args else str
            return tuple(item(v) if item in (int, float, str) else v for v in value)
        if base is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        return value
    except (argparse.ArgumentTypeError, ValueError) as e:
        raise ForceoptError(f"{where}: {'.'.join(path)}: {e}") from None


def read_settings(path: str | Path, saved_name: str) -> tuple[dict, bool]:
    """(settings, saved) of a ``--config`` path: a .toml/.json mapping of fields (saved False), or a run's
    output folder, or its saved file ``saved_name`` in it, whose resolved config is under ``config``
    (saved True)."""
    p = Path(path)
    data = read_config_file(p / saved_name if p.is_dir() else p)
    return (data["config"], True) if isinstance(data.get("config"), dict) else (data, False)


def read_config_file(path: str | Path) -> dict:
    """The nested mapping of a ``.toml`` or ``.json`` config file; one-line ForceoptError otherwise."""
    p = Path(path)
    if not p.is_file():
        raise ForceoptError(f"--config: {p} does not exist")
    try:
        if p.suffix.lower() == ".toml":
            try:
                import tomllib
            except ImportError:  # Python 3.10: the same parser, as a package
                import tomli as tomllib

            return tomllib.loads(p.read_text())
        if p.suffix.lower() == ".json":
            data = json.loads(p.read_text())
            if not isinstance(data, dict):
                raise ForceoptError(f"--config: {p} must hold a JSON object of settings")
            return data
    except (ValueError, UnicodeDecodeError) as e:  # tomllib.TOMLDecodeError and JSONDecodeError are ValueErrors
        raise ForceoptError(f"--config: {p} is not valid {p.suffix[1:].upper()}: {e}") from None
    raise ForceoptError(f"--config: {p}: expected a .toml or .json file")
