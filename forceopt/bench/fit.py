"""The fit benchmark: accuracy of ``fit_sequence`` on the synthetic benchmark, printed as JSON.

    python bench/fit_benchmark.py [--preset paper] [--seed 0] [--n-clips 30] [--priors minnorm,smooth]
                                  [--initial-state truth|data] [--jobs 2] [--out runs/bench_fit]
                                  [--max-iter N] [--warm-max-iter M]

Protocol (documented, reproducible):
- Two datasets of the preset are generated with the same seed (cached under ``--out``), without
  images, drops or outliers: *clean* (``noise_px=0``) and *noisy* (Gaussian ``noise_px=3`` per
  coordinate).
- The subset: ``--n-clips`` sequence ids of the test split drawn without replacement by
  ``numpy.random.default_rng(seed)`` from the sorted id list (all of them if the split is smaller),
  in each dataset.
- Initial state: ``truth`` (default; the paper's protocol — the clip's true initial state is given)
  or ``data`` (the reader's estimate from the annotated poses, whose velocity is a finite difference;
  forces then also absorb its error, see :mod:`forceopt.fit.pipeline`).
- Every clip is fitted once per prior (default config otherwise: SciPy + replica, μ = 0.8); a prior
  may carry a smoothness weight, ``smooth:10`` = the smooth prior with w_smooth = 10 px²/N² (the
  setting that suits noisy annotations). ``oracle`` is a diagnostic, not a method: the minimum-norm
  prior pulled towards the *true* forces instead of zero, i.e. the split the motion cannot tell is
  given. The gap between it and ``minnorm`` is what the split alone costs the net torque: the lever
  arms turn with the object during a frame while each world-frame force is held, so the frame's
  torque depends on the internal (squeeze) forces at order |F_int|·|c|·ω·Δt (DESIGN.md §3, §7).

Output: one JSON object; per dataset and prior the medians (and 90th percentiles) of kp_error_px,
net force/torque errors, per-contact force error, rotation/translation errors, fit seconds, status
counts; for the noisy data the denoising check: RMS distance of the fitted trajectory's keypoints to
the noise-free ground-truth keypoints (``rms_to_clean_px``, must be < 3√2 px) and to the noisy
annotations (``rms_to_annotations_px``, must be ≤ 1.2·3√2 px), over visible keypoints of the simulated
frames, median over clips, with pass flags.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

NOISE_PX = 3.0
ORACLE = "oracle"
METRICS = ("kp_error_px", "kp_error_init_px", "net_force_rel_error", "net_torque_rel_error", "net_torque_rms_error_Nm",
           "contact_force_rel_error", "rotation_error", "translation_error_m", "seconds")


def _dataset(out: Path, preset: str, seed: int, noise_px: float, force_frame: str = "world") -> Path:
    from forceopt.data.default import ensure_dataset
    from forceopt.data.synth import generate

    target = out / (f"{preset}-seed{seed}-noise{noise_px:g}" + ("" if force_frame == "world" else f"-{force_frame}"))
    return ensure_dataset(target, lambda tmp: generate(preset, seed, tmp, progress=False, noise_px=noise_px,
                                                       drop_prob=0.0, outlier_prob=0.0, render=False,
                                                       force_frame=force_frame))


def subset(ids: list[str], n: int, seed: int) -> list[str]:
    """The documented random subset: ``n`` of the sorted ids, drawn by default_rng(seed)."""
    ids = sorted(ids)
    if len(ids) <= n:
        return ids
    pick = np.random.default_rng(seed).choice(len(ids), size=n, replace=False)
    return [ids[i] for i in sorted(pick)]


def _rms(a: np.ndarray, b: np.ndarray, vis: np.ndarray) -> float:
    v = vis.copy()
    v[0] = False
    return float(np.sqrt((np.linalg.norm(a[v] - b[v], axis=-1) ** 2).mean()))


def fit_one(root: str, sid: str, prior: str, initial_state: str, caps: dict | None = None,
            force_frame: str = "world") -> dict:
    """Fit one clip; its summary plus the denoising distances (picklable for joblib)."""
    from forceopt.data.datasetforce import open_dataset_cached
    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.geometry.projection import state_to_keypoints_px

    seq = open_dataset_cached(root).load(sid)
    if initial_state == "truth":
        seq = dataclasses.replace(seq, state0=seq.gt_states[0].copy())
    name, _, w_smooth = prior.partition(":")
    reference = None
    if name == ORACLE:  # the minimum-norm prior pulled towards the *true* split (a diagnostic, not a method)
        name, reference = "minnorm", seq.gt_forces
    r = fit_sequence(seq, FitConfig(prior=name, w_smooth=float(w_smooth) if w_smooth else None, **(caps or {})),
                     force_reference=reference, force_frame=force_frame)
    rec = r.summary_dict()
    clean = state_to_keypoints_px(seq.gt_states, seq.object.keypoints, seq.camera)
    if np.isfinite(r.keypoints_px).all():
        rec["rms_to_clean_px"] = _rms(r.keypoints_px, clean, seq.visible)
        rec["rms_to_annotations_px"] = _rms(r.keypoints_px, seq.keypoints_px, seq.visible)
        rec["annotations_rms_to_clean_px"] = _rms(seq.keypoints_px, clean, seq.visible)
    return rec


def _stats(records: list[dict], keys) -> dict:
    out = {}
    for k in keys:
        vals = np.array([r[k] for r in records if r.get(k) is not None], float)
        if vals.size:
            out[k] = {"median": float(np.median(vals)), "p90": float(np.percentile(vals, 90))}
    return out


def run(preset: str = "paper", seed: int = 0, n_clips: int = 30, priors=("minnorm", "smooth"),
        initial_state: str = "truth", jobs: int = 1, out: str | Path = "runs/bench_fit",
        datasets=("clean", "noisy"), max_iter: int | None = None, warm_max_iter: int | None = None,
        force_frame: str = "world") -> dict:
    from joblib import Parallel, delayed

    from forceopt.data.datasetforce import DatasetForce

    out = Path(out)
    t0 = time.perf_counter()
    caps = {k: v for k, v in (("max_iter", max_iter), ("warm_max_iter", warm_max_iter)) if v is not None}
    report = {"preset": preset, "seed": seed, "n_clips": n_clips, "initial_state": initial_state, "caps": caps,
              "noise_px": NOISE_PX, "threshold_rms_px": float(NOISE_PX * np.sqrt(2)), "force_frame": force_frame,
              "datasets": {}}
    for name, noise in (("clean", 0.0), ("noisy", NOISE_PX)):
        if name not in datasets:
            continue
        root = _dataset(out, preset, seed, noise, force_frame)
        ids = subset(DatasetForce(root).sequence_ids("test"), n_clips, seed)
        per_prior = {}
        for prior in priors:
            recs = Parallel(n_jobs=jobs)(delayed(fit_one)(str(root), sid, prior, initial_state, caps, force_frame)
                                         for sid in ids)
            entry = {"n": len(recs), "status": {s: sum(r["status"] == s for r in recs)
                                                for s in sorted({r["status"] for r in recs})},
                     **_stats(recs, METRICS)}
            if name == "noisy":
                entry.update(_stats(recs, ("rms_to_clean_px", "rms_to_annotations_px", "annotations_rms_to_clean_px")))
                thr = NOISE_PX * np.sqrt(2)
                if "rms_to_clean_px" in entry:
                    entry["denoises"] = bool(entry["rms_to_clean_px"]["median"] < thr)
                    entry["within_1.2x_of_annotations"] = bool(entry["rms_to_annotations_px"]["median"] <= 1.2 * thr)
            per_prior[prior] = entry
        report["datasets"][name] = {"root": str(root), "ids": ids, "priors": per_prior}
    report["seconds"] = time.perf_counter() - t0
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper", choices=("paper", "demo", "micro"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-clips", type=int, default=30)
    p.add_argument("--priors", default="minnorm,smooth")
    p.add_argument("--initial-state", default="truth", choices=("truth", "data"))
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", default="runs/bench_fit")
    p.add_argument("--datasets", default="clean,noisy", help="which of clean,noisy to run")
    p.add_argument("--max-iter", type=int, default=None, help="every fit's iteration cap (default: FitConfig's)")
    p.add_argument("--warm-max-iter", type=int, default=None, help="every fit's warm-start window cap")
    p.add_argument("--force-frame", default="world", choices=("world", "body"),
                   help="simulator force frame of both the generated data and the fit")
    a = p.parse_args(argv)
    report = run(a.preset, a.seed, a.n_clips, tuple(a.priors.split(",")), a.initial_state, a.jobs, a.out,
                 tuple(a.datasets.split(",")), a.max_iter, a.warm_max_iter, a.force_frame)
    print(json.dumps(report, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
