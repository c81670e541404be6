"""The reliability campaign: bad inputs and faults through the real `forceopt` command, one subprocess
each, judged by what a user sees — exit status, one line on stderr?, a traceback?, partial output?

    python bench/fault_campaign.py [--work runs/faults]   # prints a markdown table, then one JSON line

Every case must end with a non-zero exit (141 for a closed stdout), exactly one line on stderr (PyBullet's
own banner excepted, which is stderr by design), no traceback, and its output path as it was before.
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


def _snapshot(path: Path) -> dict:
    if not path.exists():
        return {}
    if path.is_file():
        return {str(path): path.read_bytes()}
    return {str(p): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _run(argv: list[str], watch: Path | None, stdout=subprocess.PIPE) -> dict:
    before = _snapshot(watch) if watch else {}
    proc = subprocess.run([sys.executable, "-m", "forceopt", *argv], stdout=stdout, stderr=subprocess.PIPE,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600)
    err = [line for line in proc.stderr.decode(errors="replace").splitlines()
           if line.strip() and not line.startswith(LIB_LINES)]
    after = _snapshot(watch) if watch else {}
    return {"exit": proc.returncode, "one_line": len(err) == 1 or (proc.returncode == 141 and not err),
            "traceback": any("Traceback" in line for line in err), "partial_output": before != after,
            "stderr": err[-1] if err else ""}


def _edit_json(path: Path, fn) -> None:
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", default="runs/faults")
    a = p.parse_args(argv)
    work = Path(a.work).resolve()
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
        d = work / name
        shutil.copytree(micro, d)
        fn(d)
        return d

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
        ("fit: --solver casadi at defaults", fit + ["--solver", "casadi", "--out", str(work / "o7")], work / "o7"),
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
    from forceopt.fit.batch import _folder_lock

    with _folder_lock(locked):
        rows.append({"case": "fit --split: folder locked by another run",
                     **_run(["fit", "--split", "train", "--data", str(micro), "--out", str(locked)], locked)})
    r, w = os.pipe()
    os.close(r)
    with contextlib.ExitStack():
        rows.append({"case": "data list: stdout closed", **_run(["data", "list", "--data", str(micro)], None, stdout=w)})
    os.close(w)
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
