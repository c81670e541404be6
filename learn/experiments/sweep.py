"""A sweep: every seed of every run the experiments need, then their JSON / MD / PNG."""

from __future__ import annotations

import sys
from pathlib import Path

from forceopt.data.fileio import atomic_write_bytes, atomic_write_json
from forceopt.errors import ForceoptError
from learn.experiments.catalog import experiments
from learn.experiments.plots import plot
from learn.experiments.runner import Runner, read_record
from learn.experiments.specs import ExperimentPreset, RunSpec, view_name
from learn.experiments.stats import summarize_rows, verdicts
from learn.experiments.tables import markdown


def views_needed(exps) -> dict[RunSpec, set]:
    """Every run (without seed) of the experiments with the views read from it, in first-seen order."""
    need: dict[RunSpec, set] = {}
    for e in exps:
        for r in e.rows:
            need.setdefault(r.spec, set()).add(view_name(r))
    return need


def run_preset(preset: ExperimentPreset, only: tuple[str, ...] = (), seeds: int | None = None,
               out: Path = Path("runs/learn/experiments"), results: Path | None = None,
               progress: bool = True, command: str | None = None, train: bool = True) -> dict[str, Path]:
    """Run (or resume) the experiments and write their JSON / MD / PNG into ``results`` (default
    ``<out>/<preset>/results``); returns {name: json path}. ``train=False``: only tabulate the runs that
    already have a record."""
    seeds = preset.seeds if seeds is None else seeds
    if seeds < 1:
        raise ForceoptError(f"--seeds: must be >= 1, got {seeds}")
    all_exps = experiments(preset)
    unknown = set(only) - set(all_exps)
    if unknown:
        raise ForceoptError(f"--only: unknown experiments {sorted(unknown)}; choose from {', '.join(all_exps)}")
    exps = [all_exps[n] for n in (only or all_exps)]
    runner = Runner(preset, Path(out) / preset.name, progress)
    results = runner.root / "results" if results is None else Path(results)
    command = command or f"python -m learn.experiments --preset {preset.name} --seeds {seeds}" + \
        (f" --only {','.join(only)}" if only else "")
    need = views_needed(exps)
    records: dict[str, dict] = {}
    from tqdm import tqdm

    # claim by claim: every seed of an experiment's runs before the next experiment, so a sitting that is
    # cut off leaves whole experiments (with their intervals) rather than one seed of everything
    todo = list({spec.with_seed(s).key: (spec.with_seed(s), need[spec]) for e in exps for s in range(seeds)
                 for spec in dict.fromkeys(r.spec for r in e.rows)}.values())
    written = {}
    for spec, views in tqdm(todo, desc=f"experiments {preset.name}", unit="run", disable=not progress):
        if not train:
            rec = read_record(runner.record_path(spec))
            if rec is not None:
                records[spec.key] = rec
            continue
        try:
            records[spec.key] = runner.ensure(spec, views)
        except ForceoptError as e:  # a failed run is said on stderr; the sweep goes on
            print(f"learn.experiments: run {spec.key} failed: {e}", file=sys.stderr)
        # tables are rewritten after every run, so a sitting that is cut off leaves its results behind
        written = write_results(exps, records, preset, seeds, results, command, runner) if train else {}
    return written if train else write_results(exps, records, preset, seeds, results, command, runner)


def write_results(exps, records, preset, seeds, results: Path, command: str, runner: Runner) -> dict[str, Path]:
    results.mkdir(parents=True, exist_ok=True)
    written = {}
    for e in exps:
        lines = summarize_rows(e, records, seeds)
        runs = {}
        for r in e.rows:
            for s in range(seeds):
                key = r.spec.with_seed(s).key
                if key in records:
                    runs[key] = {k: records[key][k] for k in ("command", "config_digest", "seconds", "best_epoch",
                                                            "spec", "views")}
        todo = sorted({r.spec.with_seed(s).key for r in e.rows for s in range(seeds)} - set(runs))
        doc = {"experiment": e.name, "title": e.title, "preset": preset.name, "seeds": seeds, "command": command,
               "paper": e.paper, "claim": e.claim, "runs": runs, "not_run": todo,
               "rows": [{**ln, "metrics": {k: {"mean": v[0], "ci95": v[1], "n": v[2]}
                                           for k, v in ln["metrics"].items()},
                         **({"seconds": {"mean": ln["seconds"][0], "ci95": ln["seconds"][1]}} if "seconds" in ln
                            else {})} for ln in lines]}
        from learn.training import _clean

        checks = verdicts(e, records, seeds)
        doc["claim_check"] = checks
        atomic_write_json(results / f"{e.name}.json", _clean(doc))
        md = markdown(e, lines, preset, command, checks)
        if todo:
            md += f"\nNot run yet: {len(todo)} of {len(todo) + len(runs)} runs.\n"
        atomic_write_bytes(results / f"{e.name}.md", md.encode())
        plot(e, lines, results / f"{e.name}.png")
        written[e.name] = results / f"{e.name}.json"
    return written
