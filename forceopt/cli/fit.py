"""``forceopt fit``: fit one sequence's fingertip forces through the simulator (or a whole split).

    forceopt fit --sequence ID [--data DIR] [--config FILE] [--out DIR] [--json] [FitConfig flags]
    forceopt fit --split S [--jobs N] [--backend loky|ray|dask] ...   (batch pseudo-labelling)

Every FitConfig field is a flag (``--help`` lists the ones a user needs first, ``--help-all`` every one).

Exit codes: 0 fitted (converged or stopped at the iteration cap: see ``status``), 1 the solver failed
(recorded in the outputs), 2 a user error (one line on stderr).

The CLI fits with SciPy's least_squares only: IPOPT (``FitConfig(solver="casadi")``) does not reach its
error at the default objective (results/fit_entry_points.md), so it stays a Python-API expert option.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from forceopt.cli.common import (
    FPS_HELP,
    OUT_HELP,
    STRICT_HELP,
    add_command,
    add_config_flags,
    dataclass_from_args,
    flag,
    open_reader,
    out_dir,
)
from forceopt.configflags import Flag, apply, field_flags, given, mapping_values, read_settings
from forceopt.errors import ForceoptError
from forceopt.fit.config import FitConfig, Solver

DATA_HELP = "dataset root in the DatasetForce layout (default: the embedded demo dataset)"


@dataclass(frozen=True)
class FitCommand:
    """What ``forceopt fit`` does apart from the estimator: which data, where the outputs go, the batch.
    The estimator's settings are :class:`~forceopt.fit.config.FitConfig`'s fields, one flag each
    (:func:`fit_flags`)."""

    sequence: str = flag("", "sequence id (see `forceopt data list`)")
    data: str = flag("", DATA_HELP)
    config: str = flag("", "a .toml or .json file of FitConfig settings, or a fit's output folder / result.json "
                           "(its saved config); flags given override it")
    out: str = flag("", OUT_HELP.format("runs/fit/<sequence>, or runs/fit/<split> for a batch"))
    json: bool = flag(False, "print one JSON object with the fit's summary on stdout")
    split: str = flag("", "batch: fit every sequence of this split (train|val|test)")
    jobs: int = flag(1, "batch: parallel workers")
    backend: str = flag("loky", "batch: joblib backend", choices=("loky", "ray", "dask"))
    fps: int | None = flag(None, FPS_HELP)
    strict: bool = flag(False, STRICT_HELP)
    limit: int | None = flag(None, "batch: fit only the first N sequences of the split")
    ids: str = flag("", "batch: fit only the sequence ids listed in this file (one per line)")


def fit_flags() -> list[Flag]:
    """One flag per FitConfig field, its default the field's. ``--solver`` keeps no argparse choices: a
    value other than scipy gets :func:`fit_config`'s one line, which says what to use instead."""
    return [dataclasses.replace(f, choices=None) if f.path == ("solver",) else f for f in field_flags(FitConfig)]


def fit_config(values: dict[tuple[str, ...], object], config_file: str = "") -> FitConfig:
    """FitConfig from the defaults, then ``config_file``'s settings, then the flags given (``values``, by
    field path). The CLI fits with scipy only (module docstring)."""
    merged = {}
    if config_file:  # a settings file, or a fit's output folder / result.json (the config it ran with)
        merged = mapping_values(FitConfig, read_settings(config_file, "result.json")[0], f"--config {config_file}")
    merged.update(values)
    solver = str(merged.get(("solver",), Solver.SCIPY.value))
    if solver.lower() == Solver.CASADI.value:
        raise ForceoptError(f"--solver {solver}: not a CLI choice (IPOPT misses scipy's error at the default "
                            "objective: results/fit_entry_points.md); use --solver scipy, the default, or "
                            "FitConfig(solver='casadi') from Python")
    if solver.lower() != Solver.SCIPY.value:
        raise ForceoptError(f"--solver {solver}: unknown; the only choice is scipy (the default)")
    return apply(FitConfig(), merged)


# the package each cluster backend imports (forceopt.fit.batch_backends), to check for before any work
BACKEND_PACKAGES = {"ray": ("ray", "ray"), "dask": ("distributed", "dask[distributed]")}


def _check_backend_installed(backend: str) -> None:
    import importlib.util

    if backend in BACKEND_PACKAGES:
        module, dist = BACKEND_PACKAGES[backend]
        if importlib.util.find_spec(module) is None:
            raise ForceoptError(f"--backend {backend}: {dist} is not installed "
                                "(pip install 'forceopt[cluster]'), or use --backend loky")


def _run_split(f: FitCommand, cfg: FitConfig, root: Path) -> int:
    # The batch hook: the batch engineer's runner over this command's fit_sequence/write_fit_outputs.
    from forceopt.data.fileio import check_output_dir
    from forceopt.fit.batch import run_batch

    _check_backend_installed(f.backend)  # else run_batch has made its folder, lock and items/ by then
    out = check_output_dir(out_dir(f.out, "fit", f.split))  # before any work
    open_reader(root, fps=f.fps, strict=f.strict)  # reports dropped windows once; bad data stops here
    only = None
    if f.ids:
        only = [line.strip() for line in Path(f.ids).read_text(encoding="utf-8").splitlines() if line.strip()]
        if not only:
            raise ForceoptError(f"--ids {f.ids}: the file lists no sequence id")
    summary = run_batch(root, f.split, cfg, out, jobs=f.jobs, backend=f.backend, progress=not f.json,
                        fps=f.fps, strict=f.strict, only=only, limit=f.limit)
    if f.json:
        print(json.dumps(summary.to_json(), sort_keys=True, default=str))
    else:
        print(summary.format(), file=sys.stderr)
    return 0 if not summary.failures else 1


def run_fit(f: FitCommand, cfg: FitConfig) -> int:
    from forceopt.data.default import resolve_data_root
    from forceopt.fit import fit_sequence, write_fit_outputs
    from forceopt.fit.outputs import check_fit_output_dir

    if f.split and f.sequence:
        raise ForceoptError("--sequence and --split: give one of them")
    root = resolve_data_root(f.data or None)
    if f.split:
        return _run_split(f, cfg, root)
    if not f.sequence:
        raise ForceoptError("--sequence: required (ids: `forceopt data list`), or --split for a batch")
    out = check_fit_output_dir(out_dir(f.out, "fit", f.sequence))  # before any work
    ds = open_reader(root, fps=f.fps, strict=f.strict, sequence=f.sequence)  # parses every annotation file
    seq = ds.load(f.sequence)  # unknown ids: one line with close matches
    result = fit_sequence(seq, cfg)
    from forceopt.data.show import clip_media

    write_fit_outputs(result, out, media=clip_media(ds, seq))
    if f.json:
        record = result.summary_dict()
        record["out_dir"] = str(out)
        print(json.dumps(record, sort_keys=True))
    else:
        print(f"{result.sequence}: {result.status}, kp error {result.kp_error_px:.3f} px "
              f"(initialisation {result.kp_error_init_px:.3f} px), {result.timings.total:.2f} s -> {out}",
              file=sys.stderr)
        if not result.net_torque_observable:
            print(f"{result.sequence}: forces in the {result.force_frame} frame: the net force is observable, the net "
                  "torque is not (it depends on the finger split, which the prior sets); no torque uncertainty "
                  "is reported", file=sys.stderr)
    return 1 if result.status == "failed" else 0


def register(subparsers) -> None:
    flags = fit_flags()
    p = add_command(subparsers, "fit", FitCommand, None,
                    "fit a sequence's fingertip forces through the simulator (pseudo-labels)")
    add_config_flags(p, flags, FitConfig.CLI_FIRST, "estimator settings (FitConfig)")

    def handle(ns):
        cmd = dataclass_from_args(FitCommand, ns)
        return run_fit(cmd, fit_config(given(ns), cmd.config))
    p.set_defaults(_handler=handle)
