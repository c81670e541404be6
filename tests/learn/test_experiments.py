"""learn.experiments: the tiny preset writes every file; a killed sweep resumes without redoing finished
runs; the statistics are the t-interval."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from learn import experiments as E
from tests.common import sigkill_once_records_exist

ROOT = Path(__file__).resolve().parents[2]


def _cmd(out, results, only):
    return [sys.executable, "-m", "learn.experiments", "--preset", "tiny", "--only", only, "--out", str(out),
            "--results", str(results), "--no-progress"]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def test_mean_ci_is_the_t_interval():
    m, h, n = E.mean_ci([1.0, 2.0, 3.0, None, float("nan")])
    # t_{0.975, 2} = 4.302653; sd = 1; sqrt(3)
    assert (m, n) == (2.0, 3) and abs(h - 4.302653 / np.sqrt(3)) < 1e-5
    assert np.isnan(E.mean_ci([5.0])[1]) and E.mean_ci([])[2] == 0


def test_run_keys_are_unique_and_seeded():
    exps = E.experiments(E.PRESETS["standard"])
    specs = {r.spec for e in exps.values() for r in e.rows}
    keys = {s.with_seed(k).key for s in specs for k in range(3)}
    assert len(keys) == 3 * len(specs)
    few = next(r.spec for r in exps["fig7"].rows if r.spec.init_from is not None)
    # the fine-tuned seed-1 run starts from the seed-1 pre-training, not seed 0's
    assert few.with_seed(1).init_from.seed == 1


def test_a_run_key_with_many_settings_still_names_a_file():
    many = E.RunSpec("joint", backbone="moments", motion="only", contact_prior="fingertips", contact_residual=False,
                     decoder_contacts=False, cone_slack=0.3, torque_prior=0.1, motion_window=7, motion_context=3,
                     wrench_smooth=1e-3, torque_residual=False, reverse=True, fingertips=True, force_head="wrench")
    keys = {many.with_seed(k).key for k in range(3)} | {dataclasses.replace(many, motion_context=4).key}
    assert len(keys) == 4 and all(len(k) <= E.KEY_MAX for k in keys)
    assert all(k.startswith("joint-all-force_head=wrench-backbone=moments") for k in keys)
    assert many.key.endswith("-s0")
    short = E.RunSpec("joint", backbone="moments")
    assert short.key == "joint-all-force_head=wrench-backbone=moments-s0"  # short keys stay readable as they were


def test_kill_and_resume_does_not_redo_finished_runs(tmp_path):
    """tab4 = two runs (init-pose, gt-cp). Kill once the first record exists, rerun: the first run's record
    (and its checkpoint) are untouched, the second is completed, every file is written."""
    out, results = tmp_path / "runs", tmp_path / "results"
    records = out / "tiny" / "records"
    sigkill_once_records_exist(_cmd(out, results, "tab4"), records, at_least=1, timeout_s=300, cwd=ROOT, env=_env(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = sorted(records.glob("*.json"))
    assert len(first) == 1
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in first}
    ckpt = out / "tiny" / "runs" / first[0].stem / "ckpt_best.pt"
    ckpt_mtime = ckpt.stat().st_mtime_ns
    r = subprocess.run(_cmd(out, results, "tab4"), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    for name, (mtime, data) in before.items():
        assert (records / name).stat().st_mtime_ns == mtime and (records / name).read_bytes() == data
    assert ckpt.stat().st_mtime_ns == ckpt_mtime  # not retrained
    assert len(list(records.glob("*.json"))) == 2
    doc = json.loads((results / "tab4.json").read_text())
    assert doc["not_run"] == [] and len(doc["runs"]) == 2
    for run in doc["runs"].values():
        assert run["command"].startswith("python -m learn.train") and len(run["config_digest"]) == 16
        assert run["views"]["test"]["model"]["kp_px"] > 0
    model_rows = [row for row in doc["rows"] if row["kind"] == "model"]
    assert all(row["metrics"]["kp_px"]["n"] == 1 for row in model_rows)
    assert {row["label"] for row in doc["rows"] if row["kind"] == "baseline"} >= {"baseline: zero force",
                                                                                    "baseline: static hold"}
    md = (results / "tab4.md").read_text()
    assert "| image (s0 predicted) |" in md and "baseline: zero force" in md
    assert (results / "tab4.png").read_bytes()[:4] == b"\x89PNG"


def test_bad_arguments_are_one_line_errors(tmp_path):
    r = subprocess.run([sys.executable, "-m", "learn.experiments", "--preset", "tiny", "--only", "tab9",
                        "--out", str(tmp_path)], cwd=ROOT, env=_env(), capture_output=True, text=True)
    assert r.returncode == 2 and "tab9" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "learn.experiments", "--preset", "huge", "--out", str(tmp_path)],
                       cwd=ROOT, env=_env(), capture_output=True, text=True)
    assert r.returncode == 2 and "huge" in r.stderr and "Traceback" not in r.stderr


def test_tiny_preset_writes_every_file(tmp_path):
    """The whole tiny preset, as CI runs it (~1.5 min on 2 idle cores; several on loaded ones)."""
    out, results = tmp_path / "runs", tmp_path / "results"
    r = subprocess.run([sys.executable, "-m", "learn.experiments", "--preset", "tiny", "--out", str(out),
                        "--results", str(results), "--no-progress"], cwd=ROOT, env=_env(), capture_output=True,
                       text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    for name in E.EXPERIMENTS:
        doc = json.loads((results / f"{name}.json").read_text())
        assert doc["not_run"] == [], name
        assert (results / f"{name}.md").is_file() and (results / f"{name}.png").is_file()
    fig8 = json.loads((results / "fig8.json").read_text())
    assert [row["x"] for row in fig8["rows"] if row["kind"] == "model"] == [0.0, 10.0]
    tab3 = json.loads((results / "tab3.json").read_text())
    assert any(row["label"] == "baseline: pseudo label, train" for row in tab3["rows"])  # labels: train clips only


def test_a_sweep_writes_under_runs_unless_results_says_otherwise(tmp_path):
    """The tables go under ``<out>/<preset>/results`` (issue 24 §6: the tiny preset used to rewrite the
    committed results/learn/tiny/); --tables-only, so nothing trains."""
    r = subprocess.run([sys.executable, "-m", "learn.experiments", "--preset", "tiny", "--only", "tab4",
                        "--tables-only", "--no-progress"], check=False, cwd=tmp_path, env=_env(),
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    made = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    assert made == [f"runs/learn/experiments/tiny/results/tab4.{x}" for x in ("json", "md", "png")]
    r = subprocess.run([sys.executable, "-m", "learn.experiments", "--preset", "tiny", "--only", "tab4",
                        "--tables-only", "--no-progress", "--results", "tables"], check=False, cwd=tmp_path,
                       env=_env(), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads((tmp_path / "tables" / "tab4.json").read_text())
    assert doc["command"].endswith("--only tab4 --results tables")  # the command that rewrites these tables


def test_a_runs_command_trains_the_config_the_runner_trains(tmp_path):
    """The command a record prints, given to ``learn.train``'s parser, makes the runner's own config."""
    from learn import train as T

    runner = E.Runner(E.PRESETS["converge-paper"], tmp_path)
    spec = E.RunSpec("joint", backbone="moments", motion="only", contact_prior="fingertips", contact_residual=False,
                     decoder_contacts=False, cone_slack=0.3, motion_window=7, motion_context=3, wrench_smooth=0.1,
                     torque_residual=False, force_plane="image", kp_loss="distance", force_head="wrench", seed=2)
    argv = runner.command(spec).split("  #")[0].split()[3:]  # past "python -m learn.train"
    made = T.make_config(T.parser().parse_args(argv))
    want = runner.config(spec)
    assert made.model == want.model and made.loss == want.loss
    assert (made.data.motion_context, made.train.seed) == (want.data.motion_context, want.train.seed)
