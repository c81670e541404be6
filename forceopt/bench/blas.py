"""Does a fit's outcome depend on the BLAS kernels or thread count? The fit benchmark's clips, fitted once
per BLAS setting in a fresh process, compared clip by clip.

    python bench/blas_agreement.py --n-clips 24 --noise-levels 3,5 --force-frame world \
        --settings OPENBLAS_CORETYPE=Haswell,OPENBLAS_CORETYPE          # prints one JSON object
    python bench/blas_agreement.py table world=REPORT.json ...           # markdown table of saved reports

A setting is a ``+``-joined list of environment assignments applied to the child process that fits every
clip: ``KEY=VALUE`` sets, a bare ``KEY`` unsets (OpenBLAS picks its kernels from the CPU). The
environment decides OpenBLAS's kernel and thread count at load time, so each setting needs its own
process. The datasets, subset and initial state are the fit benchmark's (:mod:`forceopt.bench.fit`,
``--initial-state data``: the CLI path). Each clip's fitted forces are saved under ``--out`` per setting
(a rerun resumes: finished clips are not refitted).

Reported per clip: ``net_force_rel_diff`` = ‖ΣF_a − ΣF_b‖ / ‖ΣF_a‖ over all frames (Frobenius, N) between
the first setting and each other (the target is ≤ 1 % on every clip, or a verdict that says the clip is
ill-conditioned: ``ill_conditioned``), and ``outside_95_share``, the share of frames where the other
setting's net force lies outside the first one's own 95 % region (the fit's reported uncertainty).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

TARGET_REL_DIFF = 0.01


def _env(setting: str) -> dict[str, str]:
    env = dict(os.environ)
    for item in filter(None, setting.split("+")):
        key, eq, value = item.partition("=")
        if eq:
            env[key] = value
        else:
            env.pop(key, None)
    return env


def _setting_dir(out: Path, setting: str) -> Path:
    name = "".join(c if c.isalnum() or c in "=_-" else "_" for c in setting.replace("+", "__")) or "as_is"
    return out / name


def fit_clips(root: str, ids: list[str], out_dir: Path, jobs: int) -> None:
    """Fit each id of ``root`` (the benchmark's CLI path) into ``out_dir/<id>.npz``; skips finished ones."""
    from joblib import Parallel, delayed

    todo = [sid for sid in ids if not (out_dir / f"{sid}.npz").exists()]  # a failed one is retried
    Parallel(n_jobs=jobs)(delayed(_fit_to_file)(root, sid, str(out_dir / f"{sid}.npz")) for sid in todo)


def _fit_to_file(root: str, sid: str, path: str) -> None:
    """One clip's fit into ``path``; a fit that raises is recorded beside it (``.failed.txt``) and the batch
    goes on (the comparison reports it)."""
    from forceopt.bench.fit import fit_one
    from forceopt.data.fileio import atomic_write_text

    try:
        fit_one(root, sid, "default", "data", forces_out=path)
    except Exception as e:  # noqa: BLE001 — a benchmark records any failure of one item and carries on
        atomic_write_text(path[:-len(".npz")] + ".failed.txt", f"{type(e).__name__}: {e}\n")


def _worker(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--root", required=True)
    p.add_argument("--ids", required=True)
    p.add_argument("--out-dir", required=True)
    p.add_argument("--jobs", type=int, default=1)
    a = p.parse_args(argv)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fit_clips(a.root, a.ids.split(","), out, a.jobs)
    return 0


def _load(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def compare(a: dict, b: dict) -> dict:
    """One clip's agreement between two settings' saved fits (:func:`forceopt.bench.fit.fit_one`)."""
    from forceopt.fit.uncertainty import inside_95

    na, nb = a["forces"].sum(1), b["forces"].sum(1)
    scale = float(np.linalg.norm(na))
    d = na - nb
    cov = a.get("net_force_cov")  # absent in fits saved before it was, NaN for a failed fit
    # the difference against the first setting's own uncertainty: the share of frames where the other
    # setting's net force lies outside the first one's 95 % region
    share = float(np.mean(~inside_95(cov, d))) if cov is not None and np.isfinite(cov).all() else None
    return {"net_force_rel_diff": float(np.linalg.norm(d) / max(scale, 1e-12)),
            "outside_95_share": share,
            "net_force_rel_error": [float(a["net_force_rel_error"]), float(b["net_force_rel_error"])],
            "lambda": [float(a["lambda_smooth"]), float(b["lambda_smooth"])],
            "sigma_px": [float(a["sigma_px"]), float(b["sigma_px"])],
            "n_outliers": [int(a["n_outliers"]), int(b["n_outliers"])],
            "verdict": [str(a["verdict"]), str(b["verdict"])],
            "ill_conditioned": [bool(a["ill_conditioned"]), bool(b["ill_conditioned"])]}


def run(preset: str, seed: int, n_clips: int, noise_levels: tuple[float, ...], drop_prob: float,
        outlier_prob: float, force_frame: str, objects: tuple[str, ...], settings: tuple[str, ...], jobs: int,
        out: Path) -> dict:
    from forceopt.bench.fit import _dataset, subset
    from forceopt.data.datasetforce import DatasetForce

    report = {"preset": preset, "seed": seed, "n_clips": n_clips, "force_frame": force_frame,
              "objects": list(objects), "drop_prob": drop_prob, "outlier_prob": outlier_prob,
              "settings": list(settings), "target_rel_diff": TARGET_REL_DIFF, "datasets": {}}
    for noise in noise_levels:
        root = _dataset(out / "data", preset, seed, noise, drop_prob, outlier_prob, force_frame, objects)
        ids = subset(DatasetForce(root).sequence_ids("test"), n_clips, seed)
        dirs = []
        for setting in settings:
            d = _setting_dir(out / root.name, setting)
            cmd = [sys.executable, "-m", "forceopt.bench.blas", "_worker", "--root", str(root),
                   "--ids", ",".join(ids), "--out-dir", str(d), "--jobs", str(jobs)]
            subprocess.run(cmd, env=_env(setting), check=True)
            dirs.append(d)
        clips, failed = {}, {}
        for sid in ids:
            missing = [str(d / f"{sid}.failed.txt") for d in dirs if not (d / f"{sid}.npz").exists()]
            if missing:
                failed[sid] = [Path(m).read_text().strip() if Path(m).exists() else "no result" for m in missing]
                continue
            ref = _load(dirs[0] / f"{sid}.npz")
            clips[sid] = {s: compare(ref, _load(d / f"{sid}.npz")) for s, d in zip(settings[1:], dirs[1:])}
        worst = {s: max((c[s]["net_force_rel_diff"] for c in clips.values()), default=None) for s in settings[1:]}
        unexplained = {s: sorted(sid for sid, c in clips.items() if c[s]["net_force_rel_diff"] > TARGET_REL_DIFF
                                 and not any(c[s]["ill_conditioned"]))
                       for s in settings[1:]}
        report["datasets"][f"noise{noise:g}"] = {"root": str(root), "clips": clips, "max_net_force_rel_diff": worst,
                                                 "above_target_not_flagged": unexplained, "failed": failed}
    return report


def render(reports: dict[str, dict]) -> str:
    """A markdown table, one row per dataset of each named report (:func:`run`'s output) and compared
    setting: the largest net-force difference and its clip, how many clips differ by more than 0.3 % and
    1 %, how many of those the verdict calls ill-conditioned (under either setting), and the largest
    share of a clip's frames outside the first setting's 95 % region."""
    header = ("| data | noise | clips | largest difference (clip) | > 0.3 % | > 1 % | of those > 0.3 %, "
              "ill-conditioned | frames outside the 95 % region, worst clip |")
    lines = [header, "|---|---|---|---|---|---|---|---|"]
    for name, rep in reports.items():
        for key, d in rep["datasets"].items():
            for setting in rep["settings"][1:]:
                cl = {sid: c[setting] for sid, c in d["clips"].items()}
                worst = max(cl, key=lambda sid: cl[sid]["net_force_rel_diff"])
                over = [sid for sid, c in cl.items() if c["net_force_rel_diff"] > 0.003]
                big = sum(cl[sid]["net_force_rel_diff"] > TARGET_REL_DIFF for sid in over)
                flagged = sum(any(cl[sid]["ill_conditioned"]) for sid in over)
                shares = [c["outside_95_share"] for c in cl.values() if c["outside_95_share"] is not None]
                n = f"{len(cl)}" + (f" ({len(d['failed'])} failed)" if d.get("failed") else "")
                share = f"{100 * max(shares):.0f} %" if shares else "–"
                lines.append(f"| {name} | {key} | {n} | {100 * cl[worst]['net_force_rel_diff']:.2g} % ({worst}) "
                             f"| {len(over)} | {big} | {flagged} of {len(over)} | {share} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["_worker"]:
        return _worker(argv[1:])
    if argv[:1] == ["table"]:  # table NAME=FILE.json ...: the markdown table of saved reports
        reports = {}
        for item in argv[1:]:
            name, _, path = item.rpartition("=")
            reports[name or Path(path).stem] = json.loads(Path(path).read_text())
        print(render(reports))
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper", choices=("paper", "demo", "micro"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-clips", type=int, default=24)
    p.add_argument("--noise-levels", default="3,5", help="comma list of px")
    p.add_argument("--drop-prob", type=float, default=0.2)
    p.add_argument("--outlier-prob", type=float, default=0.02)
    p.add_argument("--force-frame", default="world", choices=("world", "body"))
    p.add_argument("--objects", default="", help="comma list of catalogue names replacing the preset's objects")
    p.add_argument("--settings", default="OPENBLAS_CORETYPE=Haswell,OPENBLAS_CORETYPE",
                   help="comma list of settings, each KEY=VALUE (set) or KEY (unset) joined by +; the first "
                        "is the reference")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default="runs/bench_blas")
    a = p.parse_args(argv)
    settings = tuple(a.settings.split(","))
    if len(settings) < 2:
        p.error("--settings: give at least two settings to compare")
    report = run(a.preset, a.seed, a.n_clips, tuple(float(x) for x in a.noise_levels.split(",")), a.drop_prob,
                 a.outlier_prob, a.force_frame, tuple(o for o in a.objects.split(",") if o), settings, a.jobs,
                 Path(a.out))
    print(json.dumps(report, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
