"""Training: the tiny preset learns against the baselines; checkpoints, resume, determinism; CLI errors."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from forceopt.data.pseudo_labels import write_pseudo_labels
from learn import train as T
from learn import training as TR
from learn.config import preset
from learn.evaluation import evaluate_model


def _cfg(mode, epochs, seed=10, **train_kw):
    cfg = preset("tiny", mode)
    return cfg.replace(train=dataclasses.replace(cfg.train, epochs=epochs, seed=seed, eval_every=epochs, **train_kw))


def _history(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_tiny_joint_learns_and_beats_the_baselines_on_train(tmp_path):
    """The CI-sized run: the separate stage then joint on the demo data (< 3 min on 2 cores). The
    default head starts at the static hold, so it must end below it on the clips it trained on."""
    cfg = _cfg("joint", 15, separate_epochs=10)
    run_dir = tmp_path / "joint"
    test = TR.run(cfg, None, run_dir, progress=False)
    sep, joint = _history(run_dir / "separate"), _history(run_dir)
    assert json.loads((run_dir / "status.json").read_text())["complete"]
    assert (run_dir / "separate" / "status.json").is_file() and any((run_dir / "tb").iterdir())
    for f in ("config.json", "curves.png", "ckpt_best.pt", "ckpt_last.pt", "eval_val.json", "eval_test.json",
              "forces_test.gif", "predictions_test.npz"):
        assert (run_dir / f).is_file(), f
    assert joint[-1]["train_kp"] <= 0.5 * sep[0]["train_kp"], (sep[0]["train_kp"], joint[-1]["train_kp"])
    assert set(test["baselines"]) == {"zero_force", "static_hold", "mean_cp"}
    ctx = TR.load_for_evaluation(run_dir, None, "train")
    ev = TR.evaluate_split(ctx, "train")
    model, base = ev["model"]["overall"], {k: v["overall"] for k, v in ev["baselines"].items()}
    print(json.dumps({"train_model": model, "train_baselines": base}))
    assert model["kp_px"] < base["static_hold"]["kp_px"] < base["zero_force"]["kp_px"], (model, base)
    assert model["cp_m"] < base["mean_cp"]["cp_m"], (model, base)


def test_resume_equals_an_uninterrupted_run_and_seeds_are_deterministic(tmp_path):
    cfg = _cfg("gt-cp", 4)
    full = TR.build(cfg, None, progress=False)
    TR.train_stage(full, tmp_path / "full", resume=False, progress=False)
    part = TR.build(cfg, None, progress=False)
    TR.train_stage(part, tmp_path / "part", resume=False, progress=False, stop_after=2)
    assert len(_history(tmp_path / "part")) == 2
    torch.manual_seed(123)  # a fresh process would not share the RNG: resume must restore it
    np.random.seed(5)
    again = TR.build(cfg, None, progress=False)
    TR.train_stage(again, tmp_path / "part", resume=True, progress=False)
    a = torch.load(tmp_path / "full" / "ckpt_last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "part" / "ckpt_last.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert _history(tmp_path / "full") == _history(tmp_path / "part")
    other = TR.build(_cfg("gt-cp", 4, seed=11), None, progress=False)
    TR.train_stage(other, tmp_path / "other", resume=False, progress=False)
    assert _history(tmp_path / "other")[0]["train_loss"] != _history(tmp_path / "full")[0]["train_loss"]
    # reload: the best checkpoint evaluates bit-identically to the in-memory model that wrote it
    TR.load_state(full.model, torch.load(tmp_path / "full" / "ckpt_best.pt", weights_only=False)["model"], "t")
    live = evaluate_model(full.model, full.dataset, full.table, full.backbone, full.sim, full.camera)
    ctx = TR.load_for_evaluation(tmp_path / "full" / "ckpt_best.pt", None, "val")
    reloaded = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
    assert live == reloaded


def test_regress_trains_on_pseudo_labels_joined_by_timestamps(tmp_path):
    ds = TR.ClipDataset(None, "train", load_frames=False)
    labels = {tuple(s.timestamps): s.gt_forces for s in ds.sequences}
    write_pseudo_labels(tmp_path / "pl.json", labels)
    cfg = _cfg("regress", 3)
    ctx = TR.build(cfg, None, pseudo_labels=tmp_path / "pl.json", progress=False)
    TR.train_stage(ctx, tmp_path / "r", resume=False, progress=False)
    h = _history(tmp_path / "r")
    assert h[-1]["train_force"] < h[0]["train_force"] and h[0]["clips"] == len(ds)


def _cli(capsys, *argv):
    try:
        rc = T.main(list(argv) + ["--no-progress"])
    except SystemExit as e:  # a flag argparse refuses (its one line, exit 2)
        rc = e.code
    err = capsys.readouterr().err.strip().splitlines()
    return rc, [e for e in err if e.startswith(("learn.train", "python -m learn.train"))]


def test_cli_bad_input_is_one_line_and_leaves_no_complete_run(tmp_path, capsys):
    out = ["--out", str(tmp_path)]
    rc, err = _cli(capsys, "--mode", "regress", *out)
    assert rc == 2 and len(err) == 1 and "forceopt fit --split train" in err[0]
    rc, err = _cli(capsys, "--mode", "jiont", *out)
    assert rc == 2 and "--mode: invalid choice: 'jiont'" in err[0]
    rc, err = _cli(capsys, "--preset", "huge", *out)
    assert rc == 2 and "--preset: invalid choice: 'huge'" in err[0]
    rc, err = _cli(capsys, "--data", str(tmp_path / "nope"), *out)
    assert rc == 2 and "does not exist" in err[0]
    rc, _ = _cli(capsys, "--mode", "cp-only", "--epochs", "1", "--name", "cp", *out)
    assert rc == 0
    rc, err = _cli(capsys, "--mode", "gt-cp", "--epochs", "1", "--init-from", str(tmp_path / "cp" / "ckpt_best.pt"),
                   "--name", "bad", *out)
    assert rc == 2 and len(err) == 1 and "does not fit this model" in err[0]
    assert not (tmp_path / "bad" / "status.json").exists()
    rc, err = _cli(capsys, "--mode", "gt-cp", "--preset", "tiny", "--epochs", "1", "--init-from",
                   str(tmp_path / "missing.pt"), "--name", "bad2", *out)
    assert rc == 2 and "does not exist" in err[0]


def test_a_checkpoint_from_before_surface_samples_was_dropped_still_loads(tmp_path, capsys):
    """Checkpoints written while ModelConfig had ``surface_samples`` (an unused field) reload and evaluate,
    with a warning naming the ignored key; a key no version had stays a one-line error naming it."""
    from learn.config import LearnConfig, RetiredKeyWarning
    from learn.evaluate import main as evaluate_main

    cfg = _cfg("gt-cp", 1)
    ctx = TR.build(cfg, None, progress=False)
    TR.save_checkpoint(tmp_path / "now.pt", ctx, TR.make_optimizer(ctx.model, 1e-3), 1, 0.0)
    ck = torch.load(tmp_path / "now.pt", weights_only=False)
    ck["config"]["model"]["surface_samples"] = 256  # what such a checkpoint holds
    torch.save(ck, tmp_path / "old.pt")
    with pytest.warns(RetiredKeyWarning, match=r"model\.surface_samples: ignored"):
        assert LearnConfig.from_dict(ck["config"]) == cfg
    with pytest.warns(RetiredKeyWarning):
        old = TR.load_for_evaluation(tmp_path / "old.pt", None, "val")
    new = TR.load_for_evaluation(tmp_path / "now.pt", None, "val")
    assert evaluate_model(old.model, old.dataset, old.table, old.backbone, old.sim, old.camera) == \
        evaluate_model(new.model, new.dataset, new.table, new.backbone, new.sim, new.camera)
    with pytest.warns(RetiredKeyWarning):
        assert evaluate_main(["--checkpoint", str(tmp_path / "old.pt"), "--split", "val", "--no-baselines"]) == 0
    assert json.loads(capsys.readouterr().out)["mode"] == "gt-cp"
    ck["config"]["model"]["surface_smaples"] = 256
    torch.save(ck, tmp_path / "bad.pt")
    assert evaluate_main(["--checkpoint", str(tmp_path / "bad.pt"), "--split", "val"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown keys ['surface_smaples']" in err[0], err
