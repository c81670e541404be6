"""The fit benchmark: accuracy of ``fit_sequence`` on the synthetic benchmark, printed as JSON.

    python bench/fit_benchmark.py [--preset paper] [--seed 0] [--n-clips 30] [--priors minnorm,smooth]
                                  [--initial-state truth|data] [--jobs 2] [--out runs/bench_fit]
                                  [--max-iter N] [--warm-max-iter M] [--force-frame body|world]

Protocol (documented, reproducible):
- Two datasets of the preset are generated with the same seed (cached under ``--out``), without
  images, drops or outliers: *clean* (``noise_px=0``) and *noisy* (Gaussian ``noise_px=3`` per
  coordinate), in ``--force-frame`` (default ``body``, the generator's; the fit follows the data's
  frame; body-frame cache folders end in ``-body``).
- The subset: ``--n-clips`` sequence ids of the test split drawn without replacement by
  ``numpy.random.default_rng(seed)`` from the sorted id list (all of them if the split is smaller),
  in each dataset.
- Initial state: ``truth`` (default; the paper's protocol — the clip's true initial state is given)
  or ``data`` (the reader's estimate from the annotated poses, whose velocity is a finite difference;
  forces then also absorb its error, see :mod:`forceopt.fit.pipeline`).
- Every clip is fitted once per prior (default config otherwise: SciPy + the exact CasADi model, μ = 0.8); a prior
  may carry a smoothness weight, ``smooth:10`` = the smooth prior with w_smooth = 10 px²/N² (the
  setting that suits noisy annotations). ``oracle`` is a diagnostic, not a method: the minimum-norm
  prior pulled towards the *true* forces instead of zero, i.e. the split the motion cannot tell is
  given. The gap between it and ``minnorm`` is what the split alone costs the net torque. With
  ``--force-frame world`` the lever arms turn with the object during a frame while each force is held
  fixed in the world, so the frame's torque depends on the internal (squeeze) forces at order
  |F_int|·|c|·ω·Δt (DESIGN.md §7); in the body frame the squeeze is an exact null space and the oracle
  recovers the net torque to rounding.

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
from collections import Counter
from pathlib import Path

import numpy as np

from forceopt.conventions import FORCE_FRAMES
from forceopt.fit.evidence import LAMBDA_GRID

NOISE_PX = 3.0
ORACLE = "oracle"
DEFAULT = "default"
LEGACY = "legacy"
METRICS = ("kp_error_px", "kp_error_init_px", "net_force_rel_error", "net_torque_rel_error", "net_torque_rms_error_Nm",
           "contact_force_rel_error", "rotation_error", "translation_error_m", "seconds", "sigma_px",
           "residual_rms_px", "max_finger_force_ratio", "net_force_coverage_95")


def _dataset(out: Path, preset: str, seed: int, noise_px: float, drop_prob: float = 0.0,
             outlier_prob: float = 0.0, force_frame: str = "body", objects: tuple[str, ...] = ()) -> Path:
    import hashlib

    from forceopt.data.default import ensure_dataset
    from forceopt.data.synth import generate

    tag = "" if drop_prob == 0 and outlier_prob == 0 else f"-drop{drop_prob:g}-out{outlier_prob:g}"
    # world data keeps its former cache names (it was the only frame); body data is named, never mixed up
    tag += "" if force_frame == "world" else f"-{force_frame}"
    extra = {}
    if objects:  # the preset's split plan over these objects instead (stand-ins and novel ones)
        tag += "-objs" + hashlib.sha256(",".join(objects).encode()).hexdigest()[:8]
        extra["objects"] = tuple(objects)
    target = out / f"{preset}-seed{seed}-noise{noise_px:g}{tag}"
    return ensure_dataset(target, lambda tmp: generate(preset, seed, tmp, progress=False, noise_px=noise_px,
                                                       drop_prob=drop_prob, outlier_prob=outlier_prob,
                                                       render=False, force_frame=force_frame, **extra))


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
            noise_px: float = 0.0, force_frame: str | None = None, forces_out: str | None = None) -> dict:
    """Fit one clip; its summary plus the denoising distances (picklable for joblib). ``force_frame``:
    None fits in the dataset's own frame (``seq.force_frame``), as ``forceopt fit`` does. ``forces_out``:
    also write the fitted forces with the fit's choices to this ``.npz`` (atomically; see
    :func:`save_fit`)."""
    from forceopt.data.datasetforce import open_dataset_cached
    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.fit.config import legacy_weights
    from forceopt.geometry.projection import state_to_keypoints_px

    seq = open_dataset_cached(root).load(sid)
    if prior == FLOOR:
        rec = floor_one(seq, float(noise_px))
        rec["sequence"] = sid  # pairs the floor with the fits of the same clip (forceopt.bench.table)
        rec["object_class"] = "novel" if seq.object.name.startswith("novel") else "standin"
        return rec
    if initial_state == "truth":
        seq = dataclasses.replace(seq, state0=seq.gt_states[0].copy())
    name, _, w_smooth = prior.partition(":")
    reference = None
    extra = dict(caps or {})
    if name == ORACLE:  # the minimum-norm prior pulled towards the *true* split (a diagnostic, not a method)
        name, reference = "minnorm", seq.gt_forces
    if name == DEFAULT:  # FitConfig() exactly: what `forceopt fit --sequence ID` runs
        cfg = FitConfig(**extra)
    elif name == LEGACY:  # the README's former batch setting for noisy data (px²/N² weight, early stops)
        cfg = FitConfig(prior="smooth", w_smooth=float(w_smooth or 10.0), max_iter=15, warm_max_iter=5,
                        robust_scale_px=5.0)
    elif name == "lambda":  # the default with another dimensionless smoothness weight
        cfg = FitConfig(lambda_smooth=float(w_smooth), lambda_rule="fixed", **extra)
    elif name == "config":  # the default with FitConfig fields overridden: config:refine=False+lambda_rule=fixed
        cfg = FitConfig(**{k: _literal(v) for k, v in (kv.split("=", 1) for kv in w_smooth.split("+"))}, **extra)
    else:  # a prior by name: its former fixed px²/N² weights (forceopt.fit.config.legacy_weights), as in
        # the older rows of results/README.md; ``name:w`` overrides the smoothness weight
        wm, ws = legacy_weights(name)
        cfg = FitConfig(prior=name, w_magnitude=wm, w_smooth=float(w_smooth) if w_smooth else ws, **extra)
    r = fit_sequence(seq, cfg, force_reference=reference, force_frame=force_frame)
    rec = r.summary_dict()
    if seq.has_ground_truth and r.free_net_force is not None:  # what the cone stage cost or gained
        true_net = seq.gt_forces.sum(1)
        rec["free_net_force_rel_error"] = float(np.linalg.norm(r.free_net_force - true_net) / np.linalg.norm(true_net))
    if forces_out is not None:
        save_fit(forces_out, r, rec.get("free_net_force_rel_error", np.nan))
    rec["object_class"] = "novel" if seq.object.name.startswith("novel") else "standin"
    rec["max_finger_force_ratio"] = None
    if seq.has_ground_truth and np.isfinite(r.forces).all():
        true_max = float(np.linalg.norm(seq.gt_forces, axis=-1).max())
        rec["max_finger_force_ratio"] = float(np.linalg.norm(r.forces, axis=-1).max() / max(true_max, 1e-9))
        rec["few_visible"] = bool((seq.visible[1:].sum(axis=1) < 3).any())
        if r.uncertainty is not None:
            inside = r.uncertainty.force_inside_95(r.forces.sum(1), seq.gt_forces.sum(1))
            rec["net_force_coverage_95"] = float(inside.mean())
    clean = state_to_keypoints_px(seq.gt_states, seq.object.keypoints, seq.camera)
    if np.isfinite(r.keypoints_px).all():
        rec["rms_to_clean_px"] = _rms(r.keypoints_px, clean, seq.visible)
        rec["rms_to_annotations_px"] = _rms(r.keypoints_px, seq.keypoints_px, seq.visible)
        rec["annotations_rms_to_clean_px"] = _rms(seq.keypoints_px, clean, seq.visible)
    return rec


def save_fit(path: str | Path, r, free_net_force_rel_error: float = np.nan) -> None:
    """One fit's outcome as an ``.npz`` (written atomically): forces (T−1, K, 3) N, the λ and σ̂ it chose,
    its outliers, verdict, net-force error (NaN without ground truth), the (T−1, 3, 3) N² covariance
    of its net force (NaN for a failed fit), its cone stage's shift of the net force
    (:attr:`forceopt.fit.result.FitResult.cone_shift`) and the penalty-free rounds' net-force error."""
    import io

    from forceopt.data.fileio import atomic_write_bytes

    gt = r.ground_truth
    reasons = () if r.verdict is None else r.verdict.reasons
    buf = io.BytesIO()
    np.savez(buf, forces=r.forces, lambda_smooth=np.nan if r.evidence is None else r.evidence.lambda_smooth,
             sigma_px=np.nan if r.noise is None else r.noise.sigma_px,
             n_outliers=0 if r.noise is None else r.noise.n_outliers,
             verdict="" if r.verdict is None else r.verdict.label,
             ill_conditioned=any("ill-conditioned" in x for x in reasons),
             net_force_rel_error=np.nan if gt is None else gt.net_force_rel_error, cone_shift=r.cone_shift,
             free_net_force_rel_error=free_net_force_rel_error,
             net_force_cov=np.full((len(r.forces), 3, 3), np.nan) if r.uncertainty is None
             else r.uncertainty.net_force_cov)
    atomic_write_bytes(path, buf.getvalue())


def _literal(text: str):
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


FLOOR = "floor"
# dimensionless smoothness weights the floor searches, in half decades: the whole range the fit's evidence
# chooses from (forceopt.fit.evidence.LAMBDA_GRID; it picks λ near 1e7 on many clips), since an oracle
# denied part of the fit's range is no floor
FLOOR_LAMBDAS = tuple(10.0 ** np.arange(np.log10(LAMBDA_GRID[0]), np.log10(LAMBDA_GRID[-1]) + 0.01, 0.5))


def floor_one(seq, noise_px: float) -> dict:
    """The floor row: a linear smoother at the *true* trajectory, tuned with knowledge of the truth.

    The keypoints are linearised around the true forces and true initial state (y ≈ y* + J·δ), the
    annotations' outliers (> 4σ√2 from the true keypoints) are dropped, and δ minimises
    ‖(y − y* − J·δ)/σ‖² + λ·‖D·F/(m|g|)‖² + λ_m·‖F/(m|g|)‖² with F = F* + δ (D: frame-to-frame
    differences of each finger's force; λ_m: the fit's LAMBDA_MAGNITUDE) for every λ of FLOOR_LAMBDAS; the λ with the smallest net-force error *against the
    truth* is kept. No estimator that does not know the truth does better on average with this prior
    family, so the fit is reported as a ratio to it."""
    from forceopt.fit import FitConfig
    from forceopt.fit.cone import ComponentForces, world_normals
    from forceopt.fit.config import LAMBDA_MAGNITUDE
    from forceopt.fit.costs import ReprojectionTerm
    from forceopt.fit.objective import Objective
    from forceopt.fit.pipeline import make_frame_model
    from forceopt.fit.variables import VariableLayout
    from forceopt.metrics import ground_truth_metrics
    from forceopt.objects.surface import closest_surface_points
    from forceopt.sim.base import SimConfig

    config = SimConfig(fps=int(seq.fps), gravity=tuple(float(g) for g in seq.gravity), force_frame=seq.force_frame)
    model = make_frame_model(FitConfig(), seq.object, config)  # linearised in the data's own force frame
    normals = closest_surface_points(seq.object, seq.contacts).normals
    gt = seq.gt_states
    sigma = max(float(noise_px), 1e-3)
    from forceopt.geometry.projection import state_to_keypoints_px

    clean = np.asarray(state_to_keypoints_px(gt, seq.object.keypoints, seq.camera))
    vis = seq.visible & (np.linalg.norm(np.nan_to_num(seq.keypoints_px - clean), axis=-1) <= 4 * sigma * np.sqrt(2))
    if not vis[1:].any():
        return {}
    layout = VariableLayout(ComponentForces(world_normals(gt[:-1, 3:7], normals), 0.8), seq.contacts, None,
                            gt[0, 7:13].copy(), False)
    term = ReprojectionTerm(seq.camera, seq.object.keypoints, np.where(vis[..., None], seq.keypoints_px, np.nan),
                            vis, "l2", 1.0)
    obj = Objective(model, gt[0], layout, [term])
    x = layout.x_from(seq.gt_forces)
    val = obj.evaluate(x, jacobian=True)
    J, r = val.jacobian / sigma, val.residuals / sigma
    mg = float(seq.object.mass * np.linalg.norm(seq.gravity))
    T1 = seq.n_frames - 1
    n = J.shape[1]
    D = np.kron(np.eye(T1, k=1)[:-1] - np.eye(T1)[:-1], np.eye(n // T1)) / mg
    ridge = LAMBDA_MAGNITUDE / mg ** 2  # the fit's own magnitude prior: the same prior family
    H0, g = J.T @ J + ridge * np.eye(n), J.T @ r + ridge * x  # the priors act on F = x + δ, not on δ
    best = None
    for lam in FLOOR_LAMBDAS:
        DtD = lam * D.T @ D
        delta = -np.linalg.solve(H0 + DtD, g + DtD @ x)
        forces = layout.params(x + delta).forces
        err = float(np.linalg.norm(forces.sum(1) - seq.gt_forces.sum(1)) / np.linalg.norm(seq.gt_forces.sum(1)))
        if best is None or err < best[0]:
            best = (err, lam, forces)
    err, lam, forces = best
    from forceopt.sim import make_simulator

    sim = make_simulator("torch")  # substep rotations for the torque metric, as the fit's own metrics
    sub = sim.substep_states_object(seq.object, gt, forces, seq.contacts, config)[..., 3:7]
    gt_sub = sim.substep_states_object(seq.object, gt, seq.gt_forces, seq.contacts, config)[..., 3:7]
    m = ground_truth_metrics(forces, seq.contacts, gt, seq.gt_forces, seq.contacts, gt, sub, gt_sub)
    return {"net_force_rel_error": m.net_force_rel_error, "net_torque_rel_error": m.net_torque_rel_error,
            "floor_lambda": float(lam), "status": "floor", "verdict": ""}


def few_keypoints_noted(rec: dict) -> bool:
    """Whether a clip's verdict notes its frames with too few keypoints (a note, not a reason to suspect:
    results/fit_verdict.md): read from the diagnostics the verdict decided from, not its wording."""
    return bool((rec.get("verdict_diagnostics") or {}).get("n_few_frames"))


def _stats(records: list[dict], keys) -> dict:
    out = {}
    for k in keys:
        vals = np.array([r[k] for r in records if r.get(k) is not None], float)
        if vals.size:
            out[k] = {"median": float(np.median(vals)), "p90": float(np.percentile(vals, 90))}
    return out


def _entry(recs: list[dict], noisy: bool, noise_px: float) -> dict:
    entry = {"n": len(recs), "status": dict(sorted(Counter(r["status"] for r in recs).items())),
             "verdict": dict(sorted(Counter(r.get("verdict", "") for r in recs).items())),
             **_stats(recs, METRICS)}
    few = [r for r in recs if r.get("few_visible")]
    entry["few_visible"] = {"n": len(few), "noted": sum(few_keypoints_noted(r) for r in few)}
    cov = [r["net_force_coverage_95"] for r in recs if r.get("net_force_coverage_95") is not None]
    if cov:
        entry["net_force_coverage_95_mean"] = float(np.mean(cov))
    if noisy:
        entry.update(_stats(recs, ("rms_to_clean_px", "rms_to_annotations_px", "annotations_rms_to_clean_px")))
        thr = noise_px * np.sqrt(2)
        if "rms_to_clean_px" in entry:
            entry["denoises"] = bool(entry["rms_to_clean_px"]["median"] < thr)
            entry["within_1.2x_of_annotations"] = bool(entry["rms_to_annotations_px"]["median"] <= 1.2 * thr)
    by_class = {}
    for cls in sorted({r.get("object_class", "standin") for r in recs}):
        sub = [r for r in recs if r.get("object_class", "standin") == cls]
        by_class[cls] = {"n": len(sub), **_stats(sub, ("net_force_rel_error", "net_torque_rel_error", "kp_error_px"))}
    entry["by_class"] = by_class
    return entry


def run(preset: str = "paper", seed: int = 0, n_clips: int = 30, priors=("minnorm", "smooth"),
        initial_state: str = "truth", jobs: int = 1, out: str | Path = "runs/bench_fit",
        datasets=("clean", "noisy"), max_iter: int | None = None, warm_max_iter: int | None = None,
        noise_levels: tuple[float, ...] | None = None, drop_prob: float = 0.0, outlier_prob: float = 0.0,
        jsonl: str | Path | None = None, force_frame: str = "body", objects: tuple[str, ...] = ()) -> dict:
    """The benchmark (module docstring). ``noise_levels`` replaces the clean/noisy pair by one dataset
    per level (named ``noise<level>``), each with ``drop_prob`` / ``outlier_prob``; ``jsonl``: append
    every clip's record to this file as it finishes (a long run's partial results); ``objects``: catalogue
    names replacing the preset's objects (e.g. stand-ins and ``novel_*`` objects together)."""
    from joblib import Parallel, delayed

    from forceopt.data.datasetforce import DatasetForce

    out = Path(out)
    t0 = time.perf_counter()
    caps = {k: v for k, v in (("max_iter", max_iter), ("warm_max_iter", warm_max_iter)) if v is not None}
    report = {"preset": preset, "seed": seed, "n_clips": n_clips, "initial_state": initial_state, "caps": caps,
              "noise_px": NOISE_PX, "threshold_rms_px": float(NOISE_PX * np.sqrt(2)), "datasets": {},
              "drop_prob": drop_prob, "outlier_prob": outlier_prob,
              "force_frame": force_frame, "objects": list(objects)}
    if noise_levels is None:
        plan = [(n, lvl) for n, lvl in (("clean", 0.0), ("noisy", NOISE_PX)) if n in datasets]
    else:
        plan = [(f"noise{lvl:g}", float(lvl)) for lvl in noise_levels]
    for name, noise in plan:
        root = _dataset(out, preset, seed, noise, drop_prob, outlier_prob, force_frame, objects)
        ids = subset(DatasetForce(root).sequence_ids("test"), n_clips, seed)
        per_prior = {}
        for prior in priors:
            recs = []
            for rec in Parallel(n_jobs=jobs, return_as="generator")(
                    delayed(fit_one)(str(root), sid, prior, initial_state, caps, noise, force_frame)
                    for sid in ids):
                recs.append(rec)
                if jsonl is not None:
                    with open(jsonl, "a") as f:
                        f.write(json.dumps({**rec, "dataset": name, "setting": prior}, default=str) + "\n")
            per_prior[prior] = _entry(recs, noise > 0, noise)
        report["datasets"][name] = {"root": str(root), "ids": ids, "noise_px": noise, "priors": per_prior}
    report["seconds"] = time.perf_counter() - t0
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper", choices=("paper", "demo", "micro"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-clips", type=int, default=30)
    p.add_argument("--priors", default="minnorm,smooth",
                   help="comma list: default (FitConfig()), legacy[:w] (the former README batch setting), "
                        "lambda:L (default with a fixed lambda_smooth=L), config:K=V+K=V (FitConfig fields "
                        "overridden), a prior name[:w_smooth], oracle")
    p.add_argument("--initial-state", default="truth", choices=("truth", "data"))
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", default="runs/bench_fit")
    p.add_argument("--datasets", default="clean,noisy", help="which of clean,noisy to run")
    p.add_argument("--noise-levels", default=None, help="comma list of px (replaces --datasets), e.g. 0,3,5")
    p.add_argument("--drop-prob", type=float, default=0.0)
    p.add_argument("--outlier-prob", type=float, default=0.0)
    p.add_argument("--jsonl", default=None, help="append each clip's record here as it finishes")
    p.add_argument("--max-iter", type=int, default=None, help="every fit's iteration cap (default: FitConfig's)")
    p.add_argument("--warm-max-iter", type=int, default=None, help="every fit's warm-start window cap")
    p.add_argument("--force-frame", default="body", choices=FORCE_FRAMES,
                   help="simulator force frame of both the generated data and the fit (default: body, the "
                        "generator's; world: PyBullet's WORLD_FRAME, the authors' convention)")
    p.add_argument("--objects", default="", help="comma list of catalogue names replacing the preset's objects")
    a = p.parse_args(argv)
    levels = None if a.noise_levels is None else tuple(float(x) for x in a.noise_levels.split(","))
    report = run(a.preset, a.seed, a.n_clips, tuple(a.priors.split(",")), a.initial_state, a.jobs, a.out,
                 tuple(a.datasets.split(",")), a.max_iter, a.warm_max_iter, levels, a.drop_prob, a.outlier_prob,
                 a.jsonl, a.force_frame, tuple(o for o in a.objects.split(",") if o))
    print(json.dumps(report, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
