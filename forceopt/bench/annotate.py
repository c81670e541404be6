"""Benchmark of the annotation tools and the batch runner; prints one JSON object.

    python -m forceopt.bench.annotate [--preset demo] [--seed 0] [--noise 0 2]

For each annotation noise level (px per coordinate; no dropped points, no outliers) a synthetic
dataset is generated (``forceopt.data.synth.generate``, no rendering) and, per recording:
    * ``forceopt poses``' PnP track against the true poses (rotation error 1 − ⟨q, q̂⟩², translation
      error m, solved fraction, seconds per frame);
    * ``forceopt contacts``' contact points against the true ones (m; fingers never annotated are
      left out), under the true poses and under the PnP poses, seconds per recording.
Then the batch runner's own overhead: a no-op task over many items, items per second for 1 and 2
loky workers (what a batch costs beyond its fits).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from forceopt.annotate.contacts import fingertips_px_to_contacts
from forceopt.annotate.poses import keypoints_px_to_poses
from forceopt.fit.batch import run_items
from forceopt.fit.batch_store import ItemResult


def _stats(x) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0}
    return {"n": len(x), "median": float(np.median(x)), "p95": float(np.percentile(x, 95)),
            "max": float(x.max())}


def annotation_accuracy(preset: str, seed: int, noise_px: float, workdir: Path) -> dict:
    """PnP and contact-point errors on one generated dataset (module docstring)."""
    from forceopt.data.datasetforce import DatasetForce
    from forceopt.data.synth import generate

    root = generate(preset, seed=seed, out=workdir / f"noise{noise_px:g}", progress=False, noise_px=noise_px,
                    drop_prob=0.0, outlier_prob=0.0, render=False)
    ds = DatasetForce(root)
    rot, trans, solved, pnp_s, frames = [], [], [], 0.0, 0
    cp_true, cp_pnp, cp_s, n_rec = [], [], 0.0, 0
    for rec in ds.recordings():
        obj, cam, truth = ds.object(rec.object_name), ds.config.camera, rec.gt_states[:, :7]
        t0 = time.perf_counter()
        track = keypoints_px_to_poses(rec.keypoints_px, rec.visible, obj.keypoints, cam).with_ground_truth(truth)
        pnp_s += time.perf_counter() - t0
        frames += rec.n_frames
        rot += list(track.rotation_error[track.solved])
        trans += list(track.translation_error_m[track.solved])
        solved += list(track.solved)
        if rec.fingertips_px is None or not np.isfinite(rec.fingertips_px).any():
            continue
        t0 = time.perf_counter()
        fit = fingertips_px_to_contacts(obj, cam, truth, rec.fingertips_px)
        cp_s += time.perf_counter() - t0
        n_rec += 1
        cp_true += list(fit.errors_m(rec.contacts)[fit.solved])
        keep = track.solved
        if np.isfinite(rec.fingertips_px[keep]).any():
            fit_pnp = fingertips_px_to_contacts(obj, cam, track.poses[keep], rec.fingertips_px[keep])
            cp_pnp += list(fit_pnp.errors_m(rec.contacts)[fit_pnp.solved])
    return {
        "noise_px": noise_px, "recordings": len(ds.recordings()), "frames": frames,
        "pnp": {"rotation_error": _stats(rot), "translation_error_m": _stats(trans),
                "solved_fraction": float(np.mean(solved)), "seconds_per_frame": pnp_s / max(frames, 1)},
        "contacts_true_poses_error_m": _stats(cp_true), "contacts_pnp_poses_error_m": _stats(cp_pnp),
        "contacts_seconds_per_recording": cp_s / max(n_rec, 1),
    }


def _noop(item_id: str) -> ItemResult:
    return ItemResult(item_id, "converged", {f"{item_id}@0__{item_id}@1": [[[0.0, 0.0, 0.0]] * 5]}, {"x": 1.0})


def batch_overhead(n_items: int, workdir: Path) -> dict:
    """Items per second of the runner alone (no-op task, atomic records, merge), 1 and 2 workers."""
    out = {}
    for jobs in (1, 2):
        t0 = time.perf_counter()
        run_items([f"s{i:05d}" for i in range(n_items)], _noop, workdir / f"batch{jobs}", jobs=jobs, progress=False)
        out[f"items_per_second_jobs{jobs}"] = n_items / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_items([f"s{i:05d}" for i in range(n_items)], _noop, workdir / "batch2", jobs=2, progress=False)
    out["resume_check_seconds_per_item"] = (time.perf_counter() - t0) / n_items  # all finished: skip only
    return out


def run(preset: str = "demo", seed: int = 0, noise_levels=(0.0, 2.0), n_items: int = 200) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        return {"benchmark": "annotate", "preset": preset, "seed": seed,
                "accuracy": [annotation_accuracy(preset, seed, float(n), work) for n in noise_levels],
                "batch": batch_overhead(n_items, work)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m forceopt.bench.annotate", description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="demo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, nargs="+", default=[0.0, 2.0], help="px per coordinate")
    p.add_argument("--items", type=int, default=200, help="no-op items for the batch overhead")
    a = p.parse_args(argv)
    print(json.dumps(run(a.preset, a.seed, tuple(a.noise), a.items)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
