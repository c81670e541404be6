"""Trains and evaluates one run of a sweep, resumably, and keeps its record."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from forceopt.data.fileio import atomic_write_json
from forceopt.errors import ForceoptError
from learn.experiments.specs import METRICS, ExperimentPreset, RunSpec


@dataclass
class Runner:
    """Trains and evaluates runs of one preset under ``root`` (``<out>/<preset>``)."""

    preset: ExperimentPreset
    root: Path
    progress: bool = True
    _data: Path | None = field(default=None, init=False)

    def data(self) -> Path | None:
        """The preset's dataset (generated on first use when it has a synth plan)."""
        p = self.preset
        if p.data is None:
            return None
        root = Path(p.data)
        if not (root / "synthetic" / "config.json").is_file():
            if not p.synth_plan:
                raise ForceoptError(f"preset {p.name}: dataset {root} is missing; make it with "
                                    f"`forceopt data synth --preset paper --out {root} --seed 0`")
            from forceopt.data.synth import generate
            from forceopt.data.synth.config import SplitPlan

            plan = tuple(SplitPlan(o, s, n, f) for o, s, n, f in p.synth_plan)
            generate("demo", seed=0, out=root, plan=plan, min_frames=min(f // n for _, _, n, f in p.synth_plan),
                     progress=self.progress)
        return root

    def config(self, spec: RunSpec):
        from learn import config as C

        cfg = C.preset(self.preset.learn_preset, spec.mode)
        train = dataclasses.replace(cfg.train, seed=spec.seed, epochs=spec.epochs or self.preset.epochs,
                                    separate_epochs=self.preset.separate_epochs, lr=spec.lr or cfg.train.lr,
                                    eval_every=1, lr_schedule=self.preset.lr_schedule,
                                    patience=self.preset.patience, max_grad_norm=self.preset.max_grad_norm)
        return cfg.replace(
            data=dataclasses.replace(cfg.data, objects=spec.objects, reverse=spec.reverse,
                                     motion_context=spec.motion_context),
            model=dataclasses.replace(cfg.model, force_head=spec.force_head, decoder_keypoints=spec.decoder_keypoints,
                                      motion=spec.motion, motion_window=spec.motion_window,
                                      contact_prior=spec.contact_prior,
                                      cone_slack=spec.cone_slack, contact_residual=spec.contact_residual,
                                      torque_residual=spec.torque_residual, force_plane=spec.force_plane,
                                      decoder_contacts=spec.decoder_contacts),
            backbone=dataclasses.replace(cfg.backbone, name=spec.backbone, fingertips=spec.fingertips),
            loss=dataclasses.replace(cfg.loss, torque_prior=spec.torque_prior, wrench_smooth=spec.wrench_smooth,
                                     kp=spec.kp_loss),
            sim=dataclasses.replace(cfg.sim, grad=spec.grad), train=train)

    def run_dir(self, spec: RunSpec) -> Path:
        return self.root / "runs" / spec.key

    def record_path(self, spec: RunSpec) -> Path:
        return self.root / "records" / f"{spec.key}.json"

    def command(self, spec: RunSpec) -> str:
        """The ``learn.train`` command equivalent to the run (the runner also sets eval_every = 1, which
        the CLI leaves at the preset's value)."""
        cfg = self.config(spec)
        c = [f"python -m learn.train --mode {spec.mode} --preset {self.preset.learn_preset}",
             f"--seed {spec.seed} --epochs {cfg.train.epochs}"]
        if spec.mode == "joint":
            c.append(f"--separate-epochs {cfg.train.separate_epochs}")
        if self.preset.data:
            c.append(f"--data {self.preset.data}")
        if spec.objects:
            c.append("--objects " + ",".join(spec.objects))
        if spec.reverse:
            c.append("--reverse")
        if spec.decoder_keypoints:
            c.append("--decoder-keypoints")
        if spec.fingertips:
            c.append("--fingertips")
        if not spec.contact_residual:
            c.append("--no-contact-residual")
        if not spec.decoder_contacts:
            c.append("--no-decoder-contacts")
        if not spec.torque_residual:
            c.append("--no-torque-residual")
        for flag, v, d in (("--grad", spec.grad, "exact"), ("--force-head", spec.force_head, "wrench"),
                           ("--backbone", spec.backbone, "resnet18"), ("--shots", spec.shots, 0),
                           ("--lr", spec.lr, None), ("--motion", spec.motion, "none"),
                           ("--contact-prior", spec.contact_prior, "none"), ("--torque-prior", spec.torque_prior, 0.0),
                           ("--cone-slack", spec.cone_slack, 0.0), ("--motion-window", spec.motion_window, 0),
                           ("--motion-context", spec.motion_context, 0), ("--wrench-smooth", spec.wrench_smooth, 0.0),
                           ("--kp-loss", spec.kp_loss, "squared"), ("--force-plane", spec.force_plane, "free")):
            if v != d:
                c.append(f"{flag} {v}")
        for flag, v, d in (("--lr-schedule", cfg.train.lr_schedule, "constant"), ("--patience", cfg.train.patience, 0),
                           ("--max-grad-norm", cfg.train.max_grad_norm, 0.0)):
            if v != d:
                c.append(f"{flag} {v}")
        if spec.init_from is not None:
            c.append(f"--init-from {self.run_dir(spec.init_from) / 'ckpt_best.pt'}")
        if spec.labels:
            c.append(f"--pseudo-labels {self.labels(spec.labels, create=False)}")
        c.append(f"--out {self.root / 'runs'} --name {spec.key}")
        return " ".join(c) + "  # and val every epoch (eval_every=1)"

    # -- pseudo-labels
    def labels(self, kind: str, create: bool = True) -> Path:
        """``fit``: :func:`forceopt.fit.fit_sequence` (``forceopt fit``'s pipeline, the preset's
        ``fit_config``) on every ``label_stride``-th train clip start of each recording (clips overlap and
        a fit is slow, so not the whole split); the regress model trains on the labelled clips only.
        ``true``: the synthetic ground-truth forces of the same clips, in the same file format.
        Resumable: one file per fitted clip, merged at the end."""
        out = self.root / "labels" / kind
        path = out / "pseudo_labels_train.json"
        if not create or path.is_file():
            return path
        from forceopt.data.pseudo_labels import read_pseudo_labels, write_pseudo_labels
        from learn.config import DataConfig
        from learn.data import ClipDataset

        ds = ClipDataset(self.data(), "train", DataConfig(), load_frames=False)
        chosen = [s for s in ds.sequences if int(s.meta["start_frame"]) % self.preset.label_stride == 0]
        if kind == "true":
            write_pseudo_labels(path, {tuple(s.timestamps): s.gt_forces for s in chosen if s.gt_forces is not None})
            return path
        from tqdm import tqdm

        from forceopt.fit import FitConfig, fit_sequence

        cfg = FitConfig(**dict(self.preset.fit_config))
        labels = {}
        for s in tqdm(chosen, desc="pseudo-labels (forceopt fit)", unit="clip", disable=not self.progress):
            one = out / "clips" / (hashlib.sha1(s.id.encode()).hexdigest()[:16] + ".json")
            if not one.is_file():
                r = fit_sequence(s, cfg)
                if not np.isfinite(r.forces).all():  # a failed fit leaves its clip unlabelled
                    continue
                write_pseudo_labels(one, {tuple(r.timestamps): r.forces})
            labels.update(read_pseudo_labels(one))
        if not labels:
            raise ForceoptError("pseudo-labels: every forceopt fit failed")
        write_pseudo_labels(path, labels)
        return path

    # -- one run
    def ensure(self, spec: RunSpec, views: set) -> dict:
        """The run's record, training / evaluating only what is missing (views: ``train``,
        ``separate``, ``noise:D,M``; ``test`` always)."""
        rec_path = self.record_path(spec)
        rec = read_record(rec_path)
        missing = {v for v in views if v != "test"} - set(rec["views"]) if rec else None
        if rec is not None and not missing:
            return rec
        from learn.training import run

        run_dir = self.run_dir(spec)
        cfg = self.config(spec)
        if rec is None:
            init = None
            if spec.init_from is not None:
                init = self.run_dir(spec.init_from) / "ckpt_best.pt"
                self.ensure(spec.init_from, set())
            pseudo = self.labels(spec.labels) if spec.labels else None
            t0 = time.perf_counter()
            test = run(cfg, self.data(), run_dir, pseudo, resume=True, init_from=init, shots=spec.shots,
                       progress=self.progress)
            seconds = time.perf_counter() - t0
            status = json.loads((run_dir / "status.json").read_text())
            rec = {"key": spec.key, "spec": _spec_dict(spec), "command": self.command(spec),
                   "config_digest": digest(cfg), "config": cfg.to_dict(), "seconds": seconds,
                   "seconds_note": "wall time of learn.train.run this sitting (training + evaluation; "
                                   "a resumed run counts only its last sitting)",
                   "best_epoch": status.get("best_epoch"),
                   "views": {"test": {"model": test["model"]["overall"], "per_object": test["model"]["per_object"],
                                      "baselines": {k: v["overall"] for k, v in test["baselines"].items()},
                                      "dropped_nonfinite": test["dropped_nonfinite"]}}}
            missing = {v for v in views if v != "test"}
        for v in sorted(missing):
            rec["views"][v] = self._view(spec, v)
        atomic_write_json(rec_path, rec)
        return rec

    def _view(self, spec: RunSpec, view: str) -> dict:
        from learn.evaluation import evaluate_model
        from learn.training import load_for_evaluation

        run_dir = self.run_dir(spec)
        if view == "separate":
            ev = json.loads((run_dir / "separate" / "eval_test.json").read_text())
            return {"model": ev["model"]["overall"], "baselines": {k: v["overall"] for k, v in ev["baselines"].items()}}
        if view == "train":
            from learn.evaluation import evaluate_baselines

            ctx = load_for_evaluation(run_dir, self.data(), "train")
            summary, dropped = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            # the train clips are the only ones with pseudo-labels: the replay baseline lives here
            base = evaluate_baselines(ctx.dataset, ctx.sim, ctx.camera, ctx.train_contacts)
            return {"model": summary["overall"], "dropped_nonfinite": dropped,
                    "baselines": {k: v["overall"] for k, v in base.items()}}
        if view.startswith("noise:"):
            deg, met = (float(x) for x in view.removeprefix("noise:").split(","))
            ctx = load_for_evaluation(run_dir, self.data(), "test")
            draws = [evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera,
                                    init_noise=(deg, met), seed=s)[0]["overall"]
                     for s in range(self.preset.noise_seeds)]
            keys = [k for k in METRICS if all(k in d for d in draws)]
            return {"model": {k: float(np.mean([d[k] for d in draws])) for k in keys},
                    "draws": draws, "degrees": deg, "metres": met}
        raise ForceoptError(f"unknown view {view!r}")


def read_record(path: Path) -> dict | None:
    """A run's record, or None when there is none — or when it is torn or not a record (records are
    written atomically, so that is damage from outside): said on stderr, and the run's record is then
    rebuilt from its run folder (which resumes; a finished run only re-evaluates)."""
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
        if isinstance(rec, dict) and isinstance(rec.get("views"), dict):
            return rec
    except (ValueError, UnicodeDecodeError):
        pass
    print(f"learn.experiments: warning: {path} is not a readable run record; rebuilding it", file=sys.stderr)
    return None


def _spec_dict(spec: RunSpec) -> dict:
    d = dataclasses.asdict(spec)
    d["objects"] = list(spec.objects)
    return d


def digest(cfg) -> str:
    """16 hex digits of the resolved config (what makes a run what it is)."""
    return hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]
