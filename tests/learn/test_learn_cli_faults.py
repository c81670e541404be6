"""learn's commands under bad input and faults (issue 24 §1, §3): one line on stderr, a fixed exit status,
no traceback, and the output folder as it was — checked before any work where the input allows."""

from __future__ import annotations

import errno
import json
import shutil
import subprocess

import numpy as np
import pytest
import torch

from forceopt.data.default import resolve_data_root
from forceopt.errors import ForceoptError
from learn import bench as B
from learn import evaluate as E
from learn import run_folder as RF
from learn import train as T
from learn import training as TR


def snapshot(path):
    if not path.exists():
        return None
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def cli(capsys, main, *argv):
    """(exit status, stderr lines) of an in-process run of a learn command's main()."""
    try:
        rc = main(list(argv))
    except SystemExit as e:  # argparse
        rc = e.code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return rc, err


def one_line(err, *words):
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    for w in words:
        assert w in err[0], (w, err[0])
    return err[0]


@pytest.mark.parametrize("argv, words", [
    (["--lr", "0"], ["lr: must be a positive finite number, got 0.0"]),
    (["--lr", "inf"], ["--lr", "'inf' is not a finite number"]),
    (["--lr", "x"], ["--lr", "'x' is not a number"]),
    (["--batch-size", "0"], ["batch_size: must be a whole number >= 1, got 0"]),
    (["--epochs", "0"], ["epochs: must be a whole number >= 1, got 0"]),
    (["--mode", "joint", "--separate-epochs", "0"], ["separate_epochs: must be a whole number >= 1, got 0"]),
    (["--shots", "-1"], ["--shots: must be >= 0", "-1"]),
    (["--seed", "-3"], ["seed: must be a whole number", "-3"]),
    (["--jitter", "nan"], ["--jitter", "not a finite number"]),
    (["--fd-workers", "-1"], ["fd-workers: must be a whole number >= 0"]),
    (["--name", "../elsewhere"], ["--name: '../elsewhere' must be one folder name"]),
    (["--init-from", "/no/such.pt"], ["--init-from: /no/such.pt does not exist"]),
    (["--mode", "regress", "--pseudo-labels", "/no/such.json"],
     ["--pseudo-labels: /no/such.json does not exist"]),
    (["--resume", "--overwrite"], ["--resume and --overwrite: choose one"]),
    (["--kp-loss", ""], ["--kp-loss: invalid choice: ''"]),
    (["--cone-slack", "2"], ["cone_slack: must be in [0, 1]", "2.0"]),
    (["--torque-prior", "-1"], ["torque_prior: must be a finite number >= 0", "-1.0"]),
    (["--wrench-smooth", "-1"], ["wrench_smooth: must be a finite number >= 0", "-1.0"]),
    (["--motion", "only", "--motion-window", "4"], ["motion_window: 0 (raw differences) or an odd number"]),
    (["--no-contact-residual"], ["contact_residual off", "contact_prior"]),
    (["--motion-context", "3"], ["motion_context: the context frames feed the smoothed motion channels"]),
    (["--motion", "only", "--motion-window", "7", "--motion-context", "9"], ["motion_context: must be in [0, 8]"]),
    (["--force-head", "paper", "--no-torque-residual"], ["torque_residual off", "paper"]),
    (["--force-head", "cone", "--force-plane", "ray"], ["force_plane ray", "cone"]),
    (["--fingertips"], ["fingertips: appended to a 1×1 feature", "resnet18"]),
    (["--no-such-flag"], ["unrecognized arguments: --no-such-flag"]),
])
def test_train_flags_are_checked_before_any_work(tmp_path, capsys, argv, words):
    """A value the run cannot use is one line naming it, before anything is read or written: no
    ``args.x or default`` (``--lr 0`` is refused, not replaced by the preset's rate)."""
    out = tmp_path / "runs"
    rc, err = cli(capsys, T.main, "--mode", "gt-cp", "--no-progress", "--out", str(out), *argv)
    assert rc == 2
    one_line(err, *words)
    assert not out.exists()


def test_a_flag_left_out_keeps_the_preset_and_a_flag_given_is_taken_as_given():
    args = T.parser().parse_args(["--mode", "gt-cp"])
    cfg = T.make_config(args)
    assert (cfg.train.lr, cfg.train.batch_size, cfg.train.epochs) == (3e-3, 16, 40)
    args = T.parser().parse_args(["--mode", "gt-cp", "--lr", "1e-5", "--batch-size", "1", "--jitter", "0",
                                  "--epochs", "1"])
    cfg = T.make_config(args)
    assert (cfg.train.lr, cfg.train.batch_size, cfg.data.jitter, cfg.train.epochs) == (1e-5, 1, 0.0, 1)
    assert (cfg.data.motion_context, cfg.model.torque_residual, cfg.model.force_plane, cfg.loss.kp) == \
        (0, True, "free", "squared")
    args = T.parser().parse_args(["--mode", "gt-cp", "--motion", "only", "--motion-window", "7",
                                  "--motion-context", "3", "--no-torque-residual", "--force-plane", "image",
                                  "--kp-loss", "distance"])
    cfg = T.make_config(args)
    assert (cfg.data.motion_context, cfg.model.torque_residual, cfg.model.force_plane, cfg.loss.kp) == \
        (3, False, "image", "distance")


@pytest.mark.parametrize("argv, words", [
    (["--seeds", "0", "--init-noise", "5,0.01"], ["--seeds: must be >= 1, got 0"]),
    (["--init-noise", "5"], ["--init-noise: expected DEG,M"]),
    (["--init-noise", "5,inf"], ["--init-noise: DEG and M must be finite and >= 0"]),
    (["--split", "dev"], ["--split", "invalid choice: 'dev'"]),
])
def test_evaluate_flags_are_checked_before_the_checkpoint_is_read(tmp_path, capsys, argv, words):
    rc, err = cli(capsys, E.main, "--checkpoint", str(tmp_path / "missing.pt"), *argv)
    assert rc == 2
    one_line(err, *words)


@pytest.mark.parametrize("kind", ["dict", "tensor", "bare state_dict", "model not a dict", "garbage",
                                  "empty"])
def test_a_foreign_checkpoint_is_one_line(tmp_path, capsys, kind):
    path = tmp_path / "x.pt"
    if kind == "dict":
        torch.save({"a": 1}, path)
    elif kind == "tensor":
        torch.save(torch.zeros(3), path)
    elif kind == "bare state_dict":
        torch.save(torch.nn.Linear(2, 2).state_dict(), path)
    elif kind == "model not a dict":
        torch.save({"model": 3, "config": {}}, path)
    elif kind == "garbage":
        path.write_bytes(b"PK\x03\x04 not a zip at all")
    else:
        path.write_bytes(b"")
    rc, err = cli(capsys, E.main, "--checkpoint", str(path))
    assert rc == 2
    line = one_line(err, "learn.evaluate: error: --checkpoint", str(path), "is not a learn checkpoint")
    if kind == "bare state_dict":
        assert "a bare state_dict" in line
    # the same reader guards --init-from and --resume
    with pytest.raises(ForceoptError, match="not a learn checkpoint"):
        TR._read_checkpoint(path, "--init-from", ("model",))


def test_bench_flags_are_checked_before_any_timing(capsys):
    for argv, words in ((["--batches", "0"], ["--batches: must be a whole number >= 1, got 0"]),
                        (["--warmup", "-1"], ["--warmup: must be a whole number >= 0, got -1"]),
                        (["--fd-workers", "2"], ["--fd-workers", "needs --central"]),
                        (["--preset", "huge"], ["preset: unknown value 'huge'"])):
        rc, err = cli(capsys, B.main, "--no-efficientnet", *argv)
        assert rc == 2
        one_line(err, "learn.bench: error:", *words)


def test_bench_says_when_it_times_fewer_batches_than_asked(capsys):
    """``--batches 9`` on a split of 4 tiny batches times 4 and says so (was: silently)."""
    cfg = TR.C.preset("tiny", "gt-cp")
    row = B.bench_epoch(cfg, None, batches=9, warmup=1)
    err = capsys.readouterr().err
    assert row["batches_requested"] == 9 and row["batches_timed"] == 3 and row["warmup_batches"] == 1
    assert "--batches 9: the train split has 4 batch(es) of 16" in err and "so 3 are timed" in err


def test_a_read_only_output_folder_is_refused_before_any_work(tmp_path, capsys):
    """As root the permission bits say nothing, so the folder is made immutable (chattr +i) where the file
    system allows; the check writes and deletes a probe file."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(ro)]).returncode != 0:
        ro.chmod(0o555)
    try:
        probe_ok = True
        try:
            (ro / "probe").write_text("x")
        except OSError:
            probe_ok = False
        if probe_ok:
            pytest.skip("cannot make a folder read-only here")
        rc, err = cli(capsys, T.main, "--mode", "gt-cp", "--epochs", "1", "--no-progress", "--out", str(ro))
        assert rc == 2
        line = one_line(err, "learn.train: error: output folder", str(ro))
        assert "not writable" in line or "cannot write in" in line
        assert list(ro.iterdir()) == []
    finally:
        subprocess.run(["chattr", "-i", str(ro)], capture_output=True)
        ro.chmod(0o755)


def test_a_full_disk_mid_run_is_one_line(tmp_path, capsys, monkeypatch):
    """ENOSPC while a checkpoint is written: one line naming the file, exit 2, no torn checkpoint (the
    atomic writer leaves no file); the folder is an unfinished run that --resume continues."""
    real = TR.atomic_write_bytes

    def full(path, data):
        if path.name == "ckpt_last.pt":
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, data)

    monkeypatch.setattr(TR, "atomic_write_bytes", full)
    rc, err = cli(capsys, T.main, "--mode", "gt-cp", "--epochs", "1", "--no-progress", "--out", str(tmp_path),
                  "--name", "r")
    assert rc == 2
    one_line(err, "learn.train: error: No space left on device:", "ckpt_last.pt")
    run = tmp_path / "r"
    assert not (run / "ckpt_last.pt").exists() and not (run / "status.json").exists()
    assert not [p for p in run.iterdir() if ".tmp-" in p.name]


def test_interrupt_then_guarded_resume(tmp_path, capsys, monkeypatch):
    """Ctrl-C after epoch 1 of 2 exits 130 with one line. The unfinished run then refuses a rerun without
    --resume, a resume with a changed --lr or --batch-size (naming it), and a second run while one holds
    the folder; with a torn last line of metrics.jsonl, --resume finishes it; --overwrite starts over."""
    from forceopt.data.fileio import folder_lock

    real = TR.save_checkpoint

    def interrupted(path, ctx, opt, epoch, best, extra=None):
        real(path, ctx, opt, epoch, best, extra)
        if path.name == "ckpt_last.pt" and epoch == 1:
            raise KeyboardInterrupt

    base = ["--mode", "gt-cp", "--epochs", "2", "--no-progress", "--out", str(tmp_path), "--name", "r"]
    run = tmp_path / "r"
    monkeypatch.setattr(TR, "save_checkpoint", interrupted)
    rc, err = cli(capsys, T.main, *base)
    assert rc == 130
    one_line(err, "learn.train: interrupted", "--resume")
    monkeypatch.setattr(TR, "save_checkpoint", real)
    assert not (run / "status.json").exists()
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"epoch": 2, "train_lo')  # a kill mid-append
    before = snapshot(run)
    for argv, words in (([], ["holds an unfinished run (last finished epoch 1)", "--resume", "--overwrite"]),
                        (["--resume", "--lr", "1e-2"], ["--resume:", "train.lr was 0.003, now 0.01"]),
                        (["--resume", "--batch-size", "8"], ["train.batch_size was 16, now 8"]),
                        (["--resume", "--epochs", "3"], ["train.epochs was 2, now 3"])):
        rc, err = cli(capsys, T.main, *base, *argv)
        assert rc == 2, argv
        one_line(err, *words)
        assert snapshot(run) == before
    with folder_lock(run, "test", "-"):
        rc, err = cli(capsys, T.main, *base, "--resume")
    assert rc == 2
    one_line(err, "run directory", "another run is using it", "another --name")
    assert snapshot(run) == before
    rc, err = cli(capsys, T.main, *base, "--resume")
    assert rc == 0, err
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert json.loads((run / "status.json").read_text())["complete"]
    rc, err = cli(capsys, T.main, *base)
    assert rc == 2
    one_line(err, "already holds a complete run", "--overwrite")
    rc, err = cli(capsys, T.main, *base[:3], "1", *base[4:], "--overwrite")
    assert rc == 0, err
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 1
    assert json.loads((run / "config.json").read_text())["config"]["train"]["epochs"] == 1


def test_resume_refuses_a_torn_metrics_row_before_the_checkpoints_epoch(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"epoch": 1}\n{"epoch": 2}\n{"epo\n')
    assert [r["epoch"] for r in RF.read_history(path, 2)] == [1, 2]
    path.write_text('{"epoch": 1}\nxx\n{"epoch": 3}\n')
    with pytest.raises(ForceoptError, match="line 2 is not a metrics row"):
        RF.read_history(path, 3)
    path.write_text('{"epoch": 1}\n')
    with pytest.raises(ForceoptError, match="lacks epoch 2 of the 3"):
        RF.read_history(path, 3)
    run = tmp_path / "run"  # found by the check before any work, not inside training after the lock
    run.mkdir()
    (run / "metrics.jsonl").write_text('xx\n{"epoch": 1}\n')
    with pytest.raises(ForceoptError, match="line 1 is not a metrics row"):
        RF.check(run, [RF.Stage("gt-cp", run, {})], resume=True, overwrite=False)


def test_checkpoints_carry_seeded_numpy_and_python_rng_states(tmp_path):
    """numpy's and Python's global RNG states in the checkpoint are the run's seed's, whatever ran before
    in the process, so a checkpoint is the same bytes on every run (was: unseeded states)."""
    import random

    cfg = TR.C.preset("tiny", "gt-cp")
    cfg = cfg.replace(train=TR.dataclasses.replace(cfg.train, epochs=1))
    np.random.seed(12345)
    random.seed(12345)
    ctx = TR.build(cfg, None, progress=False)
    TR.train_stage(ctx, tmp_path, resume=False, progress=False)
    rng = torch.load(tmp_path / "ckpt_last.pt", weights_only=False)["rng"]
    seeded = np.random.RandomState(cfg.train.seed).get_state()
    assert rng["numpy"][0] == seeded[0] and np.array_equal(rng["numpy"][1], seeded[1])
    assert rng["numpy"][2:] == seeded[2:]
    assert rng["python"] == random.Random(cfg.train.seed).getstate()


def _demo_copy(tmp_path):
    root = tmp_path / "data"
    shutil.copytree(resolve_data_root(None), root)
    return root


def test_a_dataset_without_visible_keypoints_is_refused_before_training(tmp_path, capsys):
    root = _demo_copy(tmp_path)
    path = root / "annotations" / "time_to_keypoint_fps_30.json"
    data = json.loads(path.read_text())
    for per_time in data.values():
        for points in per_time.values():
            for p in points.values():
                p["label"] = 3  # unusable
    path.write_text(json.dumps(data))
    out = tmp_path / "runs"
    rc, err = cli(capsys, T.main, "--mode", "gt-cp", "--epochs", "1", "--no-progress", "--data", str(root),
                  "--out", str(out))
    assert rc == 2
    one_line(err, "no visible keypoint in any clip of split train", "--mode gt-cp")
    assert not out.exists()


def test_a_corrupt_frame_is_one_line_naming_it(tmp_path, capsys):
    root = _demo_copy(tmp_path)
    frame = sorted((root / "images").rglob("*.*"))[0]
    frame.write_bytes(b"this is not a jpeg")
    out = tmp_path / "runs"
    rc, err = cli(capsys, T.main, "--mode", "gt-cp", "--epochs", "1", "--no-progress", "--data", str(root),
                  "--out", str(out))
    assert rc == 2
    one_line(err, f"frame {frame}: not a readable image")
    assert not out.exists()


def test_a_bad_feature_cache_entry_is_recomputed(tmp_path, train_ds, backbone):
    """A truncated, wrong-shape or non-finite cached feature file is rebuilt, not trusted (was: a
    traceback every run, since the file was never recomputed)."""
    from learn.features import FeatureCache

    paths = train_ds.frame_paths[:3]
    cache = FeatureCache(backbone, 224, tmp_path)
    good = cache.features(paths, progress=False).clone()
    files = sorted(cache.dir.glob("*.npy"))
    assert len(files) == 3
    files[0].write_bytes(files[0].read_bytes()[:200])  # truncated
    np.save(files[1], np.zeros((3, 2), np.float16))  # wrong shape
    bad = np.load(files[2]).copy()
    bad.flat[0] = np.inf
    np.save(files[2], bad)  # non-finite
    again = FeatureCache(backbone, 224, tmp_path).features(paths, progress=False)
    assert torch.equal(again, good)
    assert all(np.load(f).shape == tuple(good.shape[1:]) for f in files)


def test_a_read_only_feature_cache_is_one_line(tmp_path, train_ds, backbone):
    from learn.features import FeatureCache

    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache folder should be")
    with pytest.raises(ForceoptError, match=r"feature cache .*cannot create it .*FORCEOPT_CACHE"):
        FeatureCache(backbone, 224, blocker).features(train_ds.frame_paths[:1], progress=False)


def test_pseudo_labels_no_hand_applies_are_refused_and_a_partial_match_is_said(tmp_path, capsys):
    from forceopt.data.pseudo_labels import write_pseudo_labels

    ds = TR.ClipDataset(None, "train", load_frames=False)
    cfg = TR.C.preset("tiny", "regress")
    labels = {tuple(s.timestamps): s.gt_forces for s in ds.sequences[:2]}
    write_pseudo_labels(tmp_path / "some.json", labels)
    TR.build(cfg, None, pseudo_labels=tmp_path / "some.json", progress=False)
    err = capsys.readouterr().err
    assert f"labels 2 of the {len(ds.sequences)} train clips; regress trains on those 2 only" in err
    labels[next(iter(labels))] = np.full_like(labels[next(iter(labels))], 1e30)
    write_pseudo_labels(tmp_path / "absurd.json", labels)
    with pytest.raises(ForceoptError, match=r"finger force of .* times the object's weight"):
        TR.build(cfg, None, pseudo_labels=tmp_path / "absurd.json", progress=False)


def test_a_torn_experiment_record_is_rebuilt_not_a_traceback(tmp_path, capsys):
    """Records are written atomically, so a torn one is damage from outside: said once, and the sweep
    rebuilds it from the run folder (was: a JSONDecodeError traceback on every later sweep)."""
    from learn.experiments import read_record

    path = tmp_path / "r.json"
    assert read_record(path) is None and capsys.readouterr().err == ""
    for text in ('{"key": "x", "views": {"test"', "[1, 2]", '{"key": "x"}', "\xff"):
        path.write_text(text)
        assert read_record(path) is None
        assert "is not a readable run record; rebuilding it" in capsys.readouterr().err
    path.write_text(json.dumps({"key": "x", "views": {}}))
    assert read_record(path) == {"key": "x", "views": {}}
