"""A run folder guards its integrity: what it holds, whether a command may write into it, and with what.

- A folder with ``status.json`` holds a complete run; one with any other run file an **unfinished** run.
  A new run refuses both unless told: ``--resume`` continues it, ``--overwrite`` starts over (the run's
  own files are deleted; a folder holding files no run writes is never touched).
- ``--resume`` refuses a **changed setting**, naming it (the simplest honest choice: an applied change
  would make the finished epochs and the rest two different runs under one config.json). The settings
  are the resolved config plus the run's inputs (pseudo-labels, shots, init-from), compared with the
  ``config.json`` each stage wrote when it started; the data's fingerprint is compared once it is read.
- One run at a time: :func:`forceopt.data.fileio.folder_lock` on ``<run>/.lock`` while it writes.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from forceopt.errors import ForceoptError

# Every name a run writes into its folder (``separate/``: the first stage of joint, a run folder itself).
OWNED = frozenset({"config.json", "metrics.jsonl", "curves.png", "ckpt_last.pt", "ckpt_best.pt", "tb",
                   "eval_val.json", "eval_test.json", "forces_test.gif", "predictions_test.npz",
                   "status.json", "separate"})
# The run's inputs beside its config: a resumed run must be given the same ones.
INPUT_KEYS = ("pseudo_labels", "shots", "init_from")
RESUME_HINT = "resume with the run's own settings, or start over with --overwrite or another --name"


@dataclass(frozen=True)
class Stage:
    """One stage of a run: its mode, its folder and the settings it runs with (``settings``: the config
    dict and the :data:`INPUT_KEYS`)."""

    mode: str
    folder: Path
    settings: dict


@dataclass(frozen=True)
class FolderState:
    """What a run folder holds: ``complete`` (status.json), ``started`` (any run file), ``epoch`` (the
    last finished epoch of the stage in progress, when its checkpoint is readable)."""

    complete: bool
    started: bool
    epoch: int | None


def state(folder: Path) -> FolderState:
    folder = Path(folder)
    if (folder / "status.json").is_file():
        return FolderState(True, True, None)
    started = folder.is_dir() and any((folder / n).exists() for n in OWNED)
    epoch = None
    for where in (folder, folder / "separate"):
        rows = _metric_epochs(where / "metrics.jsonl")
        if rows and not (where / "status.json").is_file():
            epoch = max(rows)
    return FolderState(False, started, epoch)


def _metric_epochs(path: Path) -> list[int]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            out.append(int(json.loads(line)["epoch"]))
        except (ValueError, KeyError, TypeError):
            continue
    return out


def check(folder: Path, stages: list[Stage], resume: bool, overwrite: bool) -> None:
    """Before any work: refuse what would silently lose or mix runs (module docstring)."""
    if resume and overwrite:
        raise ForceoptError("--resume and --overwrite: choose one (continue the run, or start it over)")
    s = state(folder)
    if overwrite or not s.started:
        return
    if not resume:
        if s.complete:
            raise ForceoptError(f"run directory {folder} already holds a complete run; pass another --name, "
                                "--resume (to evaluate it again) or --overwrite")
        at = f" (last finished epoch {s.epoch})" if s.epoch is not None else ""
        raise ForceoptError(f"run directory {folder} holds an unfinished run{at}; pass --resume to continue "
                            "it or --overwrite to start over")
    for stage in stages:
        check_settings(stage)
        if not (stage.folder / "status.json").is_file():
            metric_rows(stage.folder / "metrics.jsonl")  # a torn row is found before anything is written


def metric_rows(path: Path) -> dict[int, dict]:
    """``metrics.jsonl``'s rows by epoch. A torn last line (a run killed mid-write: always past the
    checkpoint, which is saved after its row) is dropped; an unreadable row before it is a one-line
    error."""
    lines = path.read_text(errors="replace").splitlines() if path.is_file() else []
    rows = {}
    for n, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
            rows[int(row["epoch"])] = row
        except (ValueError, KeyError, TypeError):
            if n == len(lines):
                break
            raise ForceoptError(f"--resume: {path} line {n} is not a metrics row; start over with "
                                "--overwrite") from None
    return rows


def read_history(path: Path, upto: int) -> list[dict]:
    """The rows of epochs 1..``upto`` (those the checkpoint has finished), each present."""
    rows = metric_rows(path)
    missing = [e for e in range(1, upto + 1) if e not in rows]
    if missing:
        raise ForceoptError(f"--resume: {path} lacks epoch {missing[0]} of the {upto} the checkpoint has "
                            "finished; start over with --overwrite")
    return [rows[e] for e in range(1, upto + 1)]


def check_settings(stage: Stage) -> None:
    """``--resume``: the stage's saved settings (its config.json) equal the requested ones."""
    path = stage.folder / "config.json"
    if not path.is_file():
        return
    try:
        saved = json.loads(path.read_text())
        before = {"config": saved["config"], **{k: saved.get(k) for k in INPUT_KEYS}}
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise ForceoptError(f"--resume: {path} is not a run's config.json; {RESUME_HINT}") from None
    changed = differences(before, stage.settings)
    if changed:
        shown = "; ".join(f"{k} was {a!r}, now {b!r}" for k, a, b in changed[:3])
        more = f" (and {len(changed) - 3} more)" if len(changed) > 3 else ""
        raise ForceoptError(f"--resume: {stage.folder} was started with other settings: {shown}{more}; "
                            f"{RESUME_HINT}")


def check_fingerprint(stage: Stage, fingerprint: str) -> None:
    """``--resume``: the data the stage started on is the data it goes on with."""
    path = stage.folder / "config.json"
    if not path.is_file():
        return
    was = json.loads(path.read_text()).get("data_fingerprint")
    if was is not None and was != fingerprint:
        raise ForceoptError(f"--resume: {stage.folder} was started on other data (fingerprint {was}, now "
                            f"{fingerprint}); {RESUME_HINT}")


def differences(before: dict, after: dict) -> list[tuple[str, object, object]]:
    """(dotted key, before, after) for every setting that differs; the config's keys are named by their
    section (``train.lr``), the inputs by themselves (``shots``)."""
    a, b = _flat(before.get("config", {})), _flat(after.get("config", {}))
    for k in INPUT_KEYS:
        a[k], b[k] = _norm(before.get(k)), _norm(after.get(k))
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = _norm(v)
    return out


def _norm(v):
    """As JSON would hold it (a tuple as a list, a Path as text)."""
    return json.loads(json.dumps(v, default=str))


def clear(folder: Path) -> None:
    """``--overwrite``: delete the run's own files (only :data:`OWNED` names; the lock stays)."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for name in sorted(OWNED):
        p = folder / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
