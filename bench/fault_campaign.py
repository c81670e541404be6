"""The reliability campaign: bad inputs and faults through the real `forceopt` and `learn` commands, one
subprocess each, judged by what a user sees — exit status, one line on stderr?, a traceback?, partial
output?

    python bench/fault_campaign.py [--work runs/faults]   # prints a markdown table, then one JSON line

Every case must end with a non-zero exit (141 for a closed stdout, 130 for Ctrl-C), exactly one line on
stderr (PyBullet's own banner excepted, which is stderr by design), no traceback, and its output path as it
was before (after Ctrl-C: an unfinished, resumable run with no temporary file).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIB_LINES = ("pybullet build time", "argv[0]=")


def _variant(src: Path, dst: Path, fn) -> Path:
    """A copy of the dataset ``src`` at ``dst``, changed in place by ``fn(dst)``: one case's bad input."""
    shutil.copytree(src, dst)
    fn(dst)
    return dst


def _snapshot(path: Path) -> dict:
    if not path.exists():
        return {}
    if path.is_file():
        return {str(path): path.read_bytes()}
    return {str(p): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _run(argv: list[str], watch: Path | None, stdout=subprocess.PIPE, module: str = "forceopt",
         cwd: Path | None = None, env: dict | None = None) -> dict:
    before = _snapshot(watch) if watch else {}
    proc = subprocess.run([sys.executable, "-m", module, *argv], stdout=stdout, stderr=subprocess.PIPE,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}, timeout=600, cwd=cwd)
    after = _snapshot(watch) if watch else {}
    return _judge(proc.returncode, proc.stderr, before != after)


def _judge(code: int, stderr: bytes, partial: bool) -> dict:
    err = [line for line in stderr.decode(errors="replace").splitlines()
           if line.strip() and not line.startswith(LIB_LINES)]
    return {"exit": code, "one_line": len(err) == 1 or (code == 141 and not err),
            "traceback": any("Traceback" in line for line in err), "partial_output": partial,
            "stderr": err[-1] if err else ""}


def _edit_json(path: Path, fn) -> None:
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def learn_cases(work: Path, sid: str, micro: Path) -> list[dict]:
    """``learn``'s commands (issue 24): bad flags, files and faults, each judged like forceopt's. One
    1-epoch tiny run is trained first (~30 s) for the cases that need a run folder or a checkpoint."""
    import signal
    import time

    import numpy as np
    import torch

    from forceopt.data.default import resolve_data_root
    from forceopt.data.fileio import folder_lock
    from forceopt.data.pseudo_labels import write_pseudo_labels

    work.mkdir(parents=True)
    runs = work / "runs"
    base = ["--mode", "gt-cp", "--preset", "tiny", "--no-progress"]

    def train(*argv, watch=None):
        return _run(["--out", str(runs), *base, *argv], watch, module="learn.train", cwd=work)

    first = subprocess.run([sys.executable, "-m", "learn.train", *base, "--epochs", "1", "--out", str(runs),
                            "--name", "done"], cwd=work, env={**os.environ, "PYTHONPATH": str(ROOT)},
                           capture_output=True, timeout=600)
    if first.returncode != 0:
        raise SystemExit(f"fault campaign: the base learn run failed: {first.stderr.decode()[-500:]}")
    done = runs / "done"
    unfinished = runs / "unfinished"  # what a run killed after its first epoch leaves
    shutil.copytree(done, unfinished)
    for name in ("status.json", "eval_val.json", "eval_test.json", "predictions_test.npz", "forces_test.gif",
                 "curves.png"):
        (unfinished / name).unlink()
    torn = runs / "torn"  # a metrics row before the checkpoint's epoch torn
    shutil.copytree(unfinished, torn)
    (torn / "metrics.jsonl").write_text('{"epoch": 1, "tra\n{"epoch": 2}\n')
    demo = resolve_data_root(None)

    def data_variant(name, fn):
        return _variant(demo, work / name, fn)

    def corrupt_frame(d):
        sorted((d / "images").rglob("*.*"))[0].write_bytes(b"not an image")

    def no_keypoints(d):
        path = d / "annotations" / "time_to_keypoint_fps_30.json"
        data = json.loads(path.read_text())
        for per_time in data.values():
            for points in per_time.values():
                for point in points.values():
                    point["label"] = 3
        path.write_text(json.dumps(data))

    def flat_mesh(d):  # a zero-volume mesh (its convex hull flat too): was a ZeroDivisionError
        obj = d / "objects_16k" / "standin_005_tomato_soup_can" / "google_16k" / "textured.obj"
        obj.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n")

    from learn.data import ClipDataset

    seqs = ClipDataset(None, "train", load_frames=False).sequences
    write_pseudo_labels(work / "absurd.json",
                        {tuple(s.timestamps): np.full_like(s.gt_forces, 1e30) for s in seqs})
    torch.save({"a": 1}, work / "dict.pt")
    torch.save(torch.zeros(3), work / "tensor.pt")
    torch.save(torch.nn.Linear(2, 2).state_dict(), work / "state_dict.pt")
    (work / "torn.pt").write_bytes((done / "ckpt_best.pt").read_bytes()[:5000])
    a_file = work / "a_file"
    a_file.write_text("x")
    def cmd(module, *argv, watch=None):
        return _run(list(argv), watch, module=module, cwd=work)

    ev = "learn.evaluate"
    bad_frame, no_kp = data_variant("bad_frame", corrupt_frame), data_variant("no_kp", no_keypoints)
    flat = data_variant("flat", flat_mesh)
    cases = [
        ("learn.train: --lr 0", train("--lr", "0", "--name", "new", watch=runs)),
        ("learn.train: --lr inf", train("--lr", "inf", "--name", "new", watch=runs)),
        ("learn.train: --batch-size 0", train("--batch-size", "0", "--name", "new", watch=runs)),
        ("learn.train: --epochs 0", train("--epochs", "0", "--name", "new", watch=runs)),
        ("learn.train: --shots -1", train("--shots", "-1", "--name", "new", watch=runs)),
        ("learn.train: --seed -1", train("--seed", "-1", "--name", "new", watch=runs)),
        ("learn.train: --name ../x", train("--name", "../x", watch=work)),
        ("learn.train: unknown --mode", train("--mode", "jiont", watch=runs)),
        ("learn.train: bad flag", train("--no-such-flag", watch=runs)),
        ("learn.train: --out is a file", cmd("learn.train", "--out", str(a_file), *base, watch=a_file)),
        ("learn.train: --resume --lr 1e-2 (changed)",
         train("--name", "unfinished", "--resume", "--epochs", "1", "--lr", "1e-2", watch=unfinished)),
        ("learn.train: --resume --batch-size 8 (changed)",
         train("--name", "unfinished", "--resume", "--epochs", "1", "--batch-size", "8", watch=unfinished)),
        ("learn.train: unfinished run, no --resume",
         train("--name", "unfinished", "--epochs", "1", watch=unfinished)),
        ("learn.train: complete run, no --resume", train("--name", "done", "--epochs", "1", watch=done)),
        ("learn.train: --resume, torn metrics row",
         train("--name", "torn", "--resume", "--epochs", "1", watch=torn)),
        ("learn.train: corrupt frame", train("--data", str(bad_frame), "--name", "new", watch=runs)),
        ("learn.train: no visible keypoints", train("--data", str(no_kp), "--name", "new", watch=runs)),
        ("learn.train: zero-volume mesh", train("--data", str(flat), "--name", "new", watch=runs)),
        ("fit: zero-volume mesh",
         cmd("forceopt", "fit", "--sequence", "standin_005_tomato_soup_can-c000-t0000", "--data", str(flat),
             "--out", str(work / "flat_fit"), watch=work)),
        ("learn.train: pseudo-labels of 1e30 N",
         cmd("learn.train", "--out", str(runs), "--mode", "regress", "--no-progress", "--pseudo-labels",
             str(work / "absurd.json"), watch=runs)),
        ("learn.evaluate: checkpoint is a dict", cmd(ev, "--checkpoint", str(work / "dict.pt"), watch=work)),
        ("learn.evaluate: checkpoint is a tensor",
         cmd(ev, "--checkpoint", str(work / "tensor.pt"), watch=work)),
        ("learn.evaluate: a bare state_dict",
         cmd(ev, "--checkpoint", str(work / "state_dict.pt"), watch=work)),
        ("learn.evaluate: a torn checkpoint", cmd(ev, "--checkpoint", str(work / "torn.pt"), watch=work)),
        ("learn.evaluate: --seeds 0",
         cmd(ev, "--checkpoint", str(done), "--init-noise", "5,0.01", "--seeds", "0", watch=done)),
        ("learn.evaluate: --init-noise 5",
         cmd(ev, "--checkpoint", str(done), "--init-noise", "5", watch=done)),
        ("learn.bench: --batches 0", cmd("learn.bench", "--batches", "0")),
        ("learn.experiments: --seeds 0",
         cmd("learn.experiments", "--seeds", "0", "--out", str(work / "exp"), "--results", str(work / "res"),
             watch=work)),
        ("fit: --fps 0", cmd("forceopt", "fit", "--sequence", sid, "--data", str(micro), "--fps", "0",
                             "--out", str(work / "fps0"), watch=work)),
        ("fit --split: --backend ray, not installed",
         cmd("forceopt", "fit", "--split", "train", "--data", str(micro), "--backend", "ray", "--out",
             str(work / "ray"), watch=work)),
    ]
    # as root, only an immutable folder is read-only; skipped where chattr cannot
    ro, empty_cache, demo_cache = work / "ro", work / "ro_cache", work / "ro_cache_demo"
    ro.mkdir()
    empty_cache.mkdir()
    shutil.copytree(demo, demo_cache / demo.name)  # the demo data there, no features/ yet
    frozen = [ro, empty_cache, demo_cache]
    try:
        if all(subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode == 0 for d in frozen):
            cases.append(("learn.train: --out read-only (chattr +i)",
                          cmd("learn.train", "--out", str(ro), *base, watch=ro)))
            cases.append(("learn.train: read-only cache, no demo data yet",
                          _run(["--out", str(runs), *base], empty_cache, module="learn.train", cwd=work,
                               env={"FORCEOPT_CACHE": str(empty_cache)})))
            cases.append(("learn.train: read-only cache, no features yet",
                          _run(["--out", str(runs), *base], demo_cache, module="learn.train", cwd=work,
                               env={"FORCEOPT_CACHE": str(demo_cache)})))
    finally:
        for d in frozen:
            subprocess.run(["chattr", "-i", str(d)], capture_output=True)
    with folder_lock(unfinished, "campaign", "-"):
        cases.append(("learn.train: --name another run holds",
                      train("--name", "unfinished", "--resume", "--epochs", "1", watch=unfinished)))
    # Ctrl-C (SIGINT to the process group, as a terminal sends it) after the first epoch: exit 130, one
    # line; what is left is an unfinished run (resumable) with no torn or temporary file, so "partial" here
    # means a temporary file or a status.json. With --fd-workers the pool's workers get it too.
    for name, extra in (("ctrlc", ()), ("ctrlc_fd", ("--grad", "central", "--fd-workers", "2"))):
        proc = subprocess.Popen([sys.executable, "-m", "learn.train", *base, "--epochs", "2000", "--out",
                                 str(runs), "--name", name, *extra], cwd=work, start_new_session=True,
                                env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        t0 = time.time()
        ready = (runs / name / "ckpt_last.pt") if not extra else (runs / name / "config.json")
        while not ready.is_file() and time.time() - t0 < 300 and proc.poll() is None:
            time.sleep(0.2)
        time.sleep(0 if not extra else 5)  # inside a step, the workers busy
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        left = [p for p in (runs / name).rglob("*") if ".tmp-" in p.name or p.name == "status.json"]
        label = "learn.train: Ctrl-C mid-run" + (" (--grad central --fd-workers 2)" if extra else "")
        cases.append((label, _judge(proc.returncode, err, bool(left))))
    return [{"case": name, **row} for name, row in cases]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", default="runs/faults")
    a = p.parse_args(argv)
    work = Path(a.work).resolve()
    for d in ("ro", "ro_cache", "ro_cache_demo"):  # what a killed campaign left immutable
        subprocess.run(["chattr", "-i", str(work / "learn" / d)], capture_output=True)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    from forceopt.data.synth import generate

    micro = generate("micro", 0, work / "micro", progress=False, noise_px=0.0, render=False)
    from forceopt.data.datasetforce import DatasetForce

    sid = DatasetForce(micro).sequence_ids("test")[0]
    t_in = DatasetForce(micro).load(sid).timestamps[1]  # a frame of the fitted sequence
    ann = micro / "annotations"
    kp_file = ann / "time_to_keypoint_fps_30.json"
    obj_name = sid.split("-c")[0]

    def variant(name: str, fn) -> Path:
        return _variant(micro, work / name, fn)

    def bad_x(d):
        def f(data):
            data[obj_name][t_in]["0"] = {"x": "12.5px", "y": 3.0, "label": 1}
        _edit_json(d / "annotations" / kp_file.name, f)

    def nan_x(d):
        def f(data):
            data[obj_name][t_in]["0"] = {"x": None, "y": 3.0, "label": 1}
        _edit_json(d / "annotations" / kp_file.name, f)

    def wrong_rate(d):
        for n in ("time_to_obj_state_fps_30.json", "time_to_keypoint_fps_30.json"):
            (d / "annotations" / n).rename(d / "annotations" / n.replace("_30", "_60"))
        for f in (d / "annotations").glob("*fingertip*_30.json"):
            f.rename(f.with_name(f.name.replace("_30", "_60")))

    def two_rates(d):
        for n in ("time_to_obj_state_fps_30.json", "time_to_keypoint_fps_30.json"):
            shutil.copy(d / "annotations" / n, d / "annotations" / n.replace("_30", "_15"))

    a_file = work / "a_file"
    a_file.write_text("x")
    foreign = work / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    nonempty = work / "nonempty"
    nonempty.mkdir()
    (nonempty / "old.jpeg").write_text("old")
    locked = work / "locked"
    locked.mkdir()
    fit = ["fit", "--sequence", sid, "--data", str(micro)]
    cases = [
        ("fit: --out is a file", fit + ["--out", str(a_file)], a_file),
        ("fit: --out under a file", fit + ["--out", str(a_file / "sub")], a_file),
        ("fit: --out holds the user's files", fit + ["--out", str(foreign)], foreign),
        ("fit: --w-smooth inf", fit + ["--w-smooth", "inf", "--out", str(work / "o1")], work / "o1"),
        ("fit: --lambda-smooth nan", fit + ["--lambda-smooth", "nan", "--out", str(work / "o2")], work / "o2"),
        ("fit: --mu -1", fit + ["--mu", "-1", "--out", str(work / "o3")], work / "o3"),
        ("fit: --max-iter 0", fit + ["--max-iter", "0", "--out", str(work / "o4")], work / "o4"),
        ("fit: --smooth-frame object", fit + ["--smooth-frame", "object", "--out", str(work / "o4b")], work / "o4b"),
        ("fit: unknown --sequence", ["fit", "--sequence", "nope", "--data", str(micro), "--out", str(work / "o5")],
         work / "o5"),
        ("fit: missing --data", ["fit", "--sequence", sid, "--data", str(work / "absent"), "--out",
                                 str(work / "o6")], work / "o6"),
        ("fit: --solver casadi (not a CLI choice)", fit + ["--solver", "casadi", "--out", str(work / "o7")], work / "o7"),
        ("fit: --fps 24 (no such files)", fit + ["--fps", "24", "--out", str(work / "o8")], work / "o8"),
        ("fit: non-numeric keypoint x", ["fit", "--sequence", sid, "--data", str(variant("bad_x", bad_x)), "--out",
                                         str(work / "o9")], work / "o9"),
        ("fit: usable label, null x", ["fit", "--sequence", sid, "--data", str(variant("nan_x", nan_x)), "--out",
                                       str(work / "o10")], work / "o10"),
        ("data list: timestamps vs fps", ["data", "list", "--data", str(variant("rate", wrong_rate))], None),
        ("data list: two frame rates, no --fps", ["data", "list", "--data", str(variant("rates", two_rates))], None),
        ("data synth: non-empty --out", ["data", "synth", "--preset", "micro", "--out", str(nonempty), "--no-render",
                                         "--quiet"], nonempty),
        ("data synth: --out is a file", ["data", "synth", "--preset", "micro", "--out", str(a_file), "--quiet"],
         a_file),
        ("fit --split: --jobs 0", ["fit", "--split", "train", "--data", str(micro), "--jobs", "0", "--out",
                                   str(work / "b1")], work / "b1"),
        ("fit --split: --limit 0", ["fit", "--split", "train", "--data", str(micro), "--limit", "0", "--out",
                                    str(work / "b2")], work / "b2"),
        ("fit --split: --ids missing file", ["fit", "--split", "train", "--data", str(micro), "--ids",
                                             str(work / "no_ids.txt"), "--out", str(work / "b3")], work / "b3"),
        ("bad flag", ["fit", "--no-such-flag"], None),
    ]
    rows = []
    for name, args, watch in cases:
        rows.append({"case": name, **_run(args, watch)})
    from forceopt.data.fileio import folder_lock

    with folder_lock(locked, "campaign", "-"):  # another run holding the batch folder
        rows.append({"case": "fit --split: folder locked by another run",
                     **_run(["fit", "--split", "train", "--data", str(micro), "--out", str(locked)], locked)})
    r, w = os.pipe()
    os.close(r)
    with contextlib.ExitStack():
        rows.append({"case": "data list: stdout closed", **_run(["data", "list", "--data", str(micro)], None, stdout=w)})
    os.close(w)
    rows += learn_cases(work / "learn", sid, micro)
    clean = all(x["exit"] != 0 and x["one_line"] and not x["traceback"] and not x["partial_output"] for x in rows)
    print("| case | exit | one line? | traceback? | partial output? | message |")
    print("|---|---|---|---|---|---|")
    for x in rows:
        yn = lambda b: "yes" if b else "no"  # noqa: E731
        print(f"| {x['case']} | {x['exit']} | {yn(x['one_line'])} | {yn(x['traceback'])} | "
              f"{yn(x['partial_output'])} | {x['stderr'][:110].replace('|', '/')} |")
    print(json.dumps({"n_cases": len(rows), "all_clean": clean}))
    return 0 if clean else 1


if __name__ == "__main__":
    sys.exit(main())
