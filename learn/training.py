"""Training and evaluation of a run (the library behind ``python -m learn.train``, :mod:`learn.train`).

A run writes ``runs/learn/<name>/``: ``config.json`` (resolved config, git sha, data fingerprint,
backbone digest), ``metrics.jsonl`` (one line per epoch), ``curves.png``, ``ckpt_last.pt`` and
``ckpt_best.pt`` (model, optimiser, RNG states, epoch; best by **val** KP error — CP error for cp-only),
``tb/`` (TensorBoard events), ``eval_val.json`` / ``eval_test.json`` (model and baselines),
``predictions_test.npz`` (ids, forces N, contacts m, states per test clip), ``forces_test.gif`` (predicted vs true forces
on a few test clips) and, last, ``status.json`` with ``"complete": true``; a directory without it is an
unfinished run (``--resume`` continues it exactly: same batches, same dropout draws, same result).
The folder guards itself (:mod:`learn.run_folder`): a run into a folder that holds one is refused
unless ``--resume`` (itself refused, naming the setting, when a setting changed) or ``--overwrite``,
and a second run into a folder another run holds is refused. Every value is checked before any work.

``joint`` runs the paper's stages (LEARN.md §1.2): the ``separate`` model first (each branch alone: the
CP tower on L_cp, the force tower on L_kp with the true contacts), written to ``<run>/separate/`` as a
by-product, then both end to end on L_kp + w·L_cp from its weights.
"""

from __future__ import annotations

import dataclasses
import json
import random
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from forceopt.data.fileio import (
    atomic_write_bytes,
    atomic_write_json,
    check_output_dir,
    folder_lock,
    npz_bytes,
    read_json,
)
from forceopt.errors import ForceoptError
from learn import config as C
from learn import run_folder as RF
from learn.backbone import Backbone, fingertip_table, oracle_table
from learn.baselines import train_mean_contacts
from learn.data import ClipDataset, collate
from learn.evaluation import evaluate_baselines, evaluate_model
from learn.features import FeatureCache, batch_features
from learn.losses import compute_loss
from learn.metrics import finite_or_none
from learn.model import ForceModel
from learn.simulate import SimLayer

RUNS = Path("runs/learn")


def git_sha() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _clean(obj):
    """NaN -> None recursively (JSON)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return finite_or_none(obj)


@dataclass
class Context:
    """Everything one stage trains or evaluates with."""

    config: C.LearnConfig
    train: ClipDataset | None
    dataset: ClipDataset | None  # the split evaluated (val while training)
    backbone: Backbone
    table: torch.Tensor | None  # cached features of ``dataset``'s frame table
    train_table: torch.Tensor | None
    model: ForceModel
    sim: SimLayer
    camera: object
    train_contacts: dict
    checkpoint: Path | None = None
    predictions: dict | None = None


def _features(backbone, cfg, ds, progress=True):
    if cfg.backbone.name == "oracle":
        table = oracle_table(ds)
    elif not cfg.backbone.cache:
        return None
    else:
        table = FeatureCache(backbone, cfg.data.image_size).features(ds.frame_paths, progress=progress)
    if cfg.backbone.fingertips:
        table = torch.cat([table.float(), fingertip_table(ds)], 1)
    return table


def _prepare(ds: ClipDataset, cfg: C.LearnConfig, train: ClipDataset, progress: bool = False) -> None:
    """What a split needs beyond its annotations: the fingertip-fitted contacts of ``contact_prior``,
    completed from the ``train`` split's grasps."""
    if cfg.model.contacts == "tower" and cfg.model.contact_prior == "fingertips":
        ds.fit_fingertip_contacts(progress=progress)
        ds.complete_fingertip_contacts(train.grasps())


def build(cfg: C.LearnConfig, data, pseudo_labels=None, shots: int = 0, eval_split: str = "val",
          progress: bool = True) -> Context:
    """Datasets, cached features, model and simulator layer of a config (validates the inputs first)."""
    if cfg.mode == "regress" and pseudo_labels is None:
        raise ForceoptError("--mode regress needs --pseudo-labels FILE; make them with "
                            "`forceopt fit --split train --data DIR --out DIR` (it writes pseudo_labels.json)")
    load = not cfg.backbone.cache
    train = ClipDataset(data, "train", cfg.data, pseudo_labels=pseudo_labels, load_frames=load)
    if shots:
        recs = train.recordings()
        rng = np.random.default_rng(cfg.train.seed)
        chosen = set()
        for name in sorted({r[0] for r in recs}):
            mine = [r for r in recs if r[0] == name]
            chosen |= {mine[i] for i in rng.permutation(len(mine))[:shots]}
        train = ClipDataset(data, "train", cfg.data, objects=train.objects, pseudo_labels=pseudo_labels,
                            load_frames=load, recordings=chosen)
    if cfg.mode == "regress" and not any(train[i]["has_pseudo"] for i in range(len(train))):
        raise ForceoptError(f"--pseudo-labels {pseudo_labels}: no label matches a train clip of {train.root} "
                            "(make them with `forceopt fit --split train ...` on this dataset)")
    if cfg.mode == "regress":
        check_pseudo_labels(train, pseudo_labels)
    ev_cfg = dataclasses.replace(cfg.data, reverse=False)  # reversal augments training; val/test are the task
    dataset = ClipDataset(train.root, eval_split, ev_cfg, objects=train.objects, pseudo_labels=pseudo_labels,
                          load_frames=load)
    if cfg.mode != "cp-only":  # L_kp, and the val KP error that picks the best checkpoint, need keypoints
        for ds in (train, dataset):
            if not any(s.visible.any() for s in ds.sequences):
                raise ForceoptError(f"dataset {train.root}: no visible keypoint in any clip of split "
                                    f"{ds.split}, so --mode {cfg.mode} has no KP error to fit or to pick its "
                                    "best checkpoint by")
    backbone = Backbone(cfg.backbone)
    train_table = _features(backbone, cfg, train, progress)
    table = _features(backbone, cfg, dataset, progress)
    spatial = backbone.spatial(cfg.data.image_size)
    torch.manual_seed(cfg.train.seed)
    model = ForceModel(cfg.model, backbone.channels, spatial, train.reader.config.camera)
    if cfg.model.feature_norm or cfg.model.motion != "none":  # the motion channels' scales come from there too
        if train_table is None:
            from learn.evaluation import batches

            train_table = torch.cat([batch_features(backbone, None, b) .flatten(0, 1) for b in batches(train, 32)])
            model.set_feature_stats(train_table)
            train_table = None
        else:
            model.set_feature_stats(train_table)
    train_contacts = train_mean_contacts(train)
    for ds in (train, dataset):
        _prepare(ds, cfg, train, progress)
    if cfg.model.contacts == "tower" and cfg.model.contact_prior != "none":
        # an object without train clips (few-shot's held-out ones) starts at its COM
        model.set_contact_prior(torch.tensor(np.stack([train_contacts.get(n, np.zeros((5, 3)))
                                                       for n in train.objects.names])))
    if cfg.model.initial == "predicted":
        model.init_head.set_stats(torch.stack([train[i]["state0"] for i in range(len(train))]))
    sim = SimLayer.for_dataset(cfg.sim, train, seed=cfg.train.seed)  # the dataset's force frame, fps, gravity
    return Context(cfg, train, dataset, backbone, table, train_table, model, sim, train.reader.config.camera,
                   train_contacts)


MAX_LABEL_WEIGHTS = 100.0  # a finger pushing with 100 object weights is no grasp (the demo's truth: < 4)


def check_pseudo_labels(train: ClipDataset, path) -> None:
    """Refuse pseudo-labels no hand applies (a finger force above :data:`MAX_LABEL_WEIGHTS` times the
    object's weight); say on stderr when they label only some of the train clips (regress trains on
    those alone)."""
    labelled = 0
    for s in train.sequences:
        f = train.pseudo.get(tuple(s.timestamps))
        if f is None:
            continue
        labelled += 1
        ratio = float(np.linalg.norm(f, axis=-1).max()) / (s.object.mass * 9.81)
        if ratio > MAX_LABEL_WEIGHTS:
            raise ForceoptError(f"--pseudo-labels {path}: clip {s.id} has a finger force of {ratio:.3g} "
                                f"times the object's weight (more than {MAX_LABEL_WEIGHTS:g}: not a grasp; "
                                "refit it)")
    if labelled < len(train.sequences):
        print(f"learn.train: warning: --pseudo-labels {path} labels {labelled} of the {len(train.sequences)} "
              f"train clips; regress trains on those {labelled} only", file=sys.stderr)


def _rng_state():
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def _set_rng_state(s):
    torch.set_rng_state(s["torch"])
    np.random.set_state(s["numpy"])
    random.setstate(s["python"])


def save_checkpoint(path: Path, ctx: Context, opt, epoch: int, best: float, extra: dict | None = None) -> None:
    """Atomic torch.save of model, optimiser, RNG states, epoch and the config."""
    import io

    buf = io.BytesIO()
    torch.save({"model": ctx.model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch, "best": best,
                "rng": _rng_state(), "sim_rng": ctx.sim.generator.get_state(),
                "config": ctx.config.to_dict(), **(extra or {})}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_state(model, state: dict, where: str) -> None:
    """Strict load; a mismatch (another mode or width) is a one-line error naming the first bad keys."""
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        mine, theirs = set(model.state_dict()), set(state)
        missing, extra = sorted(mine - theirs)[:2], sorted(theirs - mine)[:2]
        shape = next((k for k in mine & theirs if model.state_dict()[k].shape != state[k].shape), None)
        why = (f"missing {missing}" if missing else "") + (f" unexpected {extra}" if extra else "") + \
            (f" shape of {shape}: {tuple(state[shape].shape)} vs {tuple(model.state_dict()[shape].shape)}" if shape else "")
        raise ForceoptError(f"{where}: checkpoint does not fit this model ({why.strip() or str(e).splitlines()[0]})") from None


CHECKPOINT_KEYS = ("model", "config")  # what evaluation needs; resuming needs RESUME_KEYS too


CHECKPOINT_KEYS = ("model", "config")  # what evaluation needs; resuming needs RESUME_KEYS too
RESUME_KEYS = ("model", "optimizer", "epoch", "best", "rng", "sim_rng", "config")


def _read_checkpoint(path: Path, where: str, need: tuple[str, ...] = CHECKPOINT_KEYS) -> dict:
    """A checkpoint :func:`save_checkpoint` wrote, holding ``need``; anything else (a missing or torn
    file, a tensor, a bare state_dict, another tool's dict) is a one-line ForceoptError naming it."""
    path = Path(path)
    if not path.is_file():
        raise ForceoptError(f"{where}: {path} does not exist")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 (any unpickling failure is the same user error)
        why = (str(e).strip().splitlines() or [""])[0][:80]
        raise ForceoptError(f"{where}: {path} is not a learn checkpoint (torch.load: {type(e).__name__}"
                            f"{': ' + why if why else ''}; truncated, or another tool's file)") from None
    if not isinstance(ck, dict):
        raise ForceoptError(f"{where}: {path} is not a learn checkpoint (it holds a {type(ck).__name__}, not "
                            "the dict learn.train writes)")
    missing = [k for k in need if k not in ck]
    if missing:
        bare = bool(ck) and all(isinstance(v, torch.Tensor) for v in ck.values())
        kind = "a bare state_dict" if bare else f"a dict without {', '.join(map(repr, missing))}"
        raise ForceoptError(f"{where}: {path} is not a learn checkpoint (it holds {kind}; learn.train writes "
                            "ckpt_best.pt / ckpt_last.pt)")
    if not isinstance(ck["model"], dict):
        raise ForceoptError(f"{where}: {path} is not a learn checkpoint ('model' is a "
                            f"{type(ck['model']).__name__}, not a state_dict)")
    return ck


def make_optimizer(model: torch.nn.Module, lr: float) -> torch.optim.Adam:
    """Adam (the authors': default betas, no weight decay) with the fused kernel: one pass over each
    parameter instead of a dozen (5× faster on 29 M parameters on one core; the same update to
    float rounding)."""
    return torch.optim.Adam(model.parameters(), lr=lr, fused=True)


def load_optimizer(opt: torch.optim.Adam, state: dict) -> None:
    """``opt.load_state_dict`` keeping the fused kernel (a checkpoint written before it named none)."""
    opt.load_state_dict(state)
    for g in opt.param_groups:
        g["fused"], g["foreach"] = True, None


def _selection_key(mode: str) -> str:
    """The val metric that picks the best checkpoint (and stops early)."""
    return "cp_m" if mode == "cp-only" else "kp_px"


def _selection_metric(summary: dict, mode: str) -> float:
    v = summary["overall"].get(_selection_key(mode))
    return float("inf") if v is None or not np.isfinite(v) else float(v)


def train_step(ctx: Context, opt, indices: list[int], gravity: float = 9.81) -> dict:
    """One optimiser step on the global batch ``indices`` of ``ctx.train``; returns its numbers over the
    whole batch: ``loss``, ``kp``, ``cp``, ``force`` (means over the counted clips, NaN when unused),
    ``used`` and ``dropped`` (clips). Under torchrun each rank takes its share and the step is the one
    of a single process on the whole batch (:mod:`learn.distributed`); no step when no clip counts."""
    from learn import distributed as D
    from learn.losses import counted

    cfg = ctx.config
    rank, size = D.world()
    mine = D.share(indices, rank, size)
    opt.zero_grad(set_to_none=True)
    if mine:
        batch = collate([ctx.train[j] for j in mine])
        pred = ctx.model(batch, batch_features(ctx.backbone, ctx.train_table, batch, cfg.data.jitter), ctx.sim)
        ok = counted(pred, batch, cfg.mode)
        n = D.global_sum(ok.sum())
        terms = compute_loss(pred, batch, ctx.sim.objects, ctx.camera, cfg.mode, cfg.loss, gravity, count=n)
        local = [float(terms.total.detach()), terms.kp, terms.cp, terms.force, terms.n_used, terms.n_dropped]
    else:  # fewer clips than ranks: this rank adds nothing, but joins every all-reduce
        n, terms = D.global_sum(torch.zeros((), dtype=torch.int64)), None
        local = [0.0] * 6
    if int(n):
        if terms is not None:
            terms.total.backward()
        D.sum_gradients(ctx.model)
        if cfg.train.max_grad_norm > 0:  # after the sum: every rank clips the same gradient
            torch.nn.utils.clip_grad_norm_(ctx.model.parameters(), cfg.train.max_grad_norm)
        opt.step()
    loss, kp, cp, force, used, dropped = D.sum_floats(local)
    return {"loss": loss, "kp": kp, "cp": cp, "force": force, "used": int(used), "dropped": int(dropped)}


def train_stage(ctx: Context, run_dir: Path, resume: bool, progress: bool = True,
                stop_after: int | None = None) -> dict:
    """Train ``ctx.config.train.epochs`` epochs, writing the run files into ``run_dir``; returns the best
    val score and the history. ``stop_after``: leave after that many epochs (an interruption, for tests)."""
    from learn import distributed as D

    cfg = ctx.config
    epochs = cfg.train.epochs
    main = D.is_main()
    if main and D.distributed() and D.rank_drawn_randomness(cfg):
        print(f"learn.train: note: under torchrun {', '.join(D.rank_drawn_randomness(cfg))} draw per rank, "
              "so the steps match one process's in distribution, not draw for draw", file=sys.stderr)
    run_dir.mkdir(parents=True, exist_ok=True)
    opt = make_optimizer(ctx.model, cfg.train.lr)
    start, best = 0, float("inf")
    metrics_path = run_dir / "metrics.jsonl"
    history = []
    if resume and (run_dir / "ckpt_last.pt").is_file():
        ck = _read_checkpoint(run_dir / "ckpt_last.pt", "--resume", RESUME_KEYS)
        load_state(ctx.model, ck["model"], "--resume")
        load_optimizer(opt, ck["optimizer"])
        _set_rng_state(ck["rng"])
        ctx.sim.generator.set_state(ck["sim_rng"])
        start, best = ck["epoch"], ck["best"]
        history = RF.read_history(metrics_path, start)
    else:
        # numpy's and Python's global RNGs draw nothing in training, but the checkpoint saves their
        # states: seeded, a checkpoint is the same bytes on every run
        np.random.seed(cfg.train.seed)
        random.seed(cfg.train.seed)
        if metrics_path.exists() and main:
            metrics_path.unlink()
        if main and cfg.train.select_initial:
            summary, _ = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            score = _selection_metric(summary, cfg.mode)
            if np.isfinite(score):
                best = score
                save_checkpoint(run_dir / "ckpt_best.pt", ctx, opt, 0, best)
    if main:
        atomic_write_bytes(metrics_path, "".join(json.dumps(h, sort_keys=True) + "\n" for h in history).encode())
    gravity = float(np.linalg.norm(ctx.sim.sim_config.effective_gravity()))
    writer = None
    if main:
        from tensorboardX import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"))
    bar = tqdm(range(start, epochs), desc=f"train {cfg.mode}", unit="epoch", disable=not progress, leave=False)
    stopped = None
    for epoch in bar:
        if _stale(history, cfg.train.patience, cfg.mode):  # also on resume: an early stop stays stopped
            stopped = epoch
            break
        for group in opt.param_groups:
            group["lr"] = cfg.train.lr_at(epoch)
        ctx.model.train()
        g = torch.Generator().manual_seed(cfg.train.seed * 100003 + epoch)  # resume-safe order
        order = torch.randperm(len(ctx.train), generator=g).tolist()
        sums = {"loss": 0.0, "kp": 0.0, "cp": 0.0, "force": 0.0}
        n_batches, dropped, used = 0, 0, 0
        for i in range(0, len(order), cfg.train.batch_size):
            step = train_step(ctx, opt, order[i:i + cfg.train.batch_size], gravity)  # the combined batch's
            for k in sums:
                sums[k] += step[k]
            n_batches += 1
            dropped += step["dropped"]
            used += step["used"]
        row = {"epoch": epoch + 1, "dropped_nonfinite": dropped, "clips": used, "lr": cfg.train.lr_at(epoch),
               **{f"train_{k}": v / max(n_batches, 1) for k, v in sums.items()}}
        if main and ((epoch + 1) % cfg.train.eval_every == 0 or epoch + 1 == epochs):
            summary, vdrop = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            row.update({f"val_{k}": v for k, v in summary["overall"].items() if k != "n_clips"})
            row["val_dropped_nonfinite"] = vdrop
            row["val_clips"] = summary["n_clips"]  # rank 0 evaluates the whole split, each clip once
            score = _selection_metric(summary, cfg.mode)
            if score < best:
                best = score
                save_checkpoint(run_dir / "ckpt_best.pt", ctx, opt, epoch + 1, best)
        history.append(_clean(row))
        if writer is not None:
            for k, v in history[-1].items():
                if isinstance(v, (int, float)) and k != "epoch":
                    writer.add_scalar(k, v, epoch + 1)
            writer.flush()
        if main:
            with open(metrics_path, "a") as f:
                f.write(json.dumps(history[-1], sort_keys=True) + "\n")
            save_checkpoint(run_dir / "ckpt_last.pt", ctx, opt, epoch + 1, best)
        if stop_after is not None and epoch + 1 >= stop_after:
            break
        bar.set_postfix(loss=f"{row['train_loss']:.4g}")
    bar.close()
    if writer is not None:
        writer.close()
    if main and history and (history[-1]["epoch"] == epochs or stopped is not None) \
            and not (run_dir / "ckpt_best.pt").is_file():
        key = "CP" if cfg.mode == "cp-only" else "KP"
        raise ForceoptError(f"{run_dir}: the val {key} error was not finite in any of {epochs} epoch(s), so "
                            f"there is no best checkpoint (a diverged model? see {metrics_path})")
    if main:
        plot_curves(history, run_dir / "curves.png", cfg.mode)
    return {"best_val": best, "epochs": epochs, "history": history, "stopped_early_at": stopped}


def _stale(history: list[dict], patience: int, mode: str) -> bool:
    """True when the last ``patience`` val evaluations of ``history`` all failed to improve on the best
    before them (early stopping; 0 = never)."""
    if patience <= 0:
        return False
    key = "val_" + _selection_key(mode)
    scores = [h[key] for h in history if isinstance(h.get(key), (int, float)) and np.isfinite(h[key])]
    if len(scores) <= patience:
        return False
    return min(scores[-patience:]) >= min(scores[:-patience])


def plot_curves(history: list[dict], path: Path, mode: str) -> None:
    """Train loss and val KP (or CP) error per epoch (a standalone Figure: pyplot's backend is left alone)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.2))
    ax = fig.subplots(1, 2)
    ep = [h["epoch"] for h in history]
    ax[0].plot(ep, [h["train_loss"] for h in history], label="train loss")
    for k in ("train_kp", "train_cp", "train_force"):
        if any(h.get(k) is not None for h in history):
            ax[0].plot(ep, [h.get(k) for h in history], label=k, alpha=0.7)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("epoch")
    ax[0].legend(fontsize=7)
    key = "val_cp_m" if mode == "cp-only" else "val_kp_px"
    vals = [(h["epoch"], h[key]) for h in history if h.get(key) is not None]
    if vals:
        ax[1].plot(*zip(*vals), "o-", label=key)
    if mode != "cp-only":
        tr = [(h["epoch"], h["val_cp_m"]) for h in history if h.get("val_cp_m") is not None]
        if tr:
            ax2 = ax[1].twinx()
            ax2.plot(*zip(*tr), "s--", color="C1", label="val_cp_m")
            ax2.set_ylabel("val CP error (m)")
    ax[1].set_xlabel("epoch")
    ax[1].set_ylabel(key)
    ax[1].set_title(mode)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    atomic_write_bytes(path, buf.getvalue())


def gif_panels(img: np.ndarray, predicted, true) -> np.ndarray:
    """One frame of ``forces_test.gif``: the prediction (left) beside the truth (right), each panel named
    in its corner, since the two look alike (forceopt.viz overlays)."""
    from forceopt import viz

    return np.concatenate([viz.draw_overlay(img, dataclasses.replace(predicted, label="predicted")),
                           viz.draw_overlay(img, dataclasses.replace(true, label="true"))], axis=1)


def force_gif(ctx: Context, path: Path, n_clips: int = 3) -> None:
    """A GIF of a few evaluation clips: predicted (left) vs true (right) forces drawn with forceopt.viz, each
    panel labelled."""
    from forceopt import viz
    from learn.data import load_frame
    from learn.evaluation import batches

    ds = ctx.dataset
    idx = [i for i in range(len(ds)) if ds[i]["has_gt"]][:n_clips] or list(range(min(n_clips, len(ds))))
    batch = collate([ds[i] for i in idx])
    with torch.no_grad():
        ctx.model.eval()
        pred = ctx.model(batch, batch_features(ctx.backbone, ctx.table, batch), ctx.sim)
    if pred.forces is None:
        return
    frames = []
    size = (ctx.config.data.image_size, ctx.config.data.image_size)
    for b in range(len(batch)):
        imgs = [(load_frame(ds.frame_paths[r], size[0]).permute(1, 2, 0).numpy() * 255).astype(np.uint8)
                for r in batch.frame_index[b].tolist()]
        kp = np.where(batch.visible[b].numpy()[..., None], batch.keypoints_px[b].numpy(), np.nan)
        left = viz.overlays_for_sequence(kp, pred.states[b, :, :7].numpy(), pred.contacts_used[b].numpy(), ctx.camera,
                                         size, forces=pred.forces[b].numpy(), force_scale=0.03)
        truth = batch.gt_forces[b].numpy() if bool(batch.has_gt[b]) else None
        right = viz.overlays_for_sequence(kp, batch.poses[b].numpy(), batch.contacts[b].numpy(), ctx.camera, size,
                                          forces=truth, force_scale=0.03)
        frames += [gif_panels(img, left[t], right[t]) for t, img in enumerate(imgs)]
    viz.write_gif(path, frames, fps=5)
    del batches


def stages(cfg: C.LearnConfig, run_dir: Path, pseudo_labels=None, shots: int = 0,
           init_from=None) -> list[RF.Stage]:
    """The stages of a run in order (joint: the separate stage into ``<run>/separate`` first)."""
    inputs = {"pseudo_labels": None if pseudo_labels is None else str(pseudo_labels), "shots": shots,
              "init_from": None if init_from is None else str(init_from)}
    if cfg.mode != "joint":
        return [RF.Stage(cfg.mode, run_dir, {"config": cfg.to_dict(), **inputs})]
    sep = cfg.replace(mode="separate", model=dataclasses.replace(cfg.model, **C.mode_parts("separate")),
                      train=dataclasses.replace(cfg.train, epochs=cfg.train.separate_epochs))
    # the joint stage starts from the separate stage's weights, not from --init-from
    return [RF.Stage("separate", run_dir / "separate", {"config": sep.to_dict(), **inputs}),
            RF.Stage("joint", run_dir, {"config": cfg.to_dict(), **inputs})]


def run(cfg: C.LearnConfig, data, run_dir: Path, pseudo_labels=None, resume=False, init_from=None, shots=0,
        progress=True, overwrite=False) -> dict:
    """Train ``cfg`` (joint: both stages) into ``run_dir``; returns the test evaluation.

    Before any work it refuses what would lose or mix runs (:mod:`learn.run_folder`): a complete or
    unfinished run without ``resume`` / ``overwrite``, a resume with a changed setting, an output folder
    that cannot be written; while it writes, it holds the folder's lock."""
    import contextlib

    from learn import distributed as D
    distributed = D.init_if_needed()
    run_dir = Path(run_dir)
    check_output_dir(run_dir, RF.OWNED, try_write=True)
    plan = stages(cfg, run_dir, pseudo_labels, shots, init_from)
    RF.check(run_dir, plan, resume, overwrite)
    if distributed:
        torch.distributed.barrier()  # every rank has read the folder before rank 0 writes it
    ctx = None
    prev_state = None
    locked = False
    with contextlib.ExitStack() as held:
        for stage in plan:
            mode, where, scfg = stage.mode, stage.folder, C.LearnConfig.from_dict(stage.settings["config"])
            ctx = build(scfg, data, pseudo_labels, shots, progress=progress)  # validates before any write
            if resume:
                RF.check_fingerprint(stage, ctx.train.fingerprint())
            if D.is_main() and not locked:  # the first write is near: lock, look again
                locked = True
                held.enter_context(folder_lock(run_dir, "run directory",
                                               "wait for it to finish or pass another --name"))
                RF.check(run_dir, plan, resume, overwrite)
                if overwrite:
                    RF.clear(run_dir)
            if prev_state is not None:
                load_state(ctx.model, prev_state, f"stage {mode}")
            elif init_from is not None:
                ck = _read_checkpoint(Path(init_from), "--init-from", ("model",))
                load_state(ctx.model, ck["model"], f"--init-from {init_from}")
            identity = (f"random init, seed {scfg.backbone.seed}"
                        if scfg.backbone.name == "resnet18" and not scfg.backbone.weights else "pretrained")
            meta = {"config": scfg.to_dict(), "git_sha": git_sha(), "data_root": str(ctx.train.root),
                    "data_fingerprint": ctx.train.fingerprint(), "backbone_digest": ctx.backbone.digest,
                    "backbone_identity": f"{scfg.backbone.name} ({identity})",
                    **{k: stage.settings[k] for k in RF.INPUT_KEYS},
                    "train_clips": len(ctx.train), "val_clips": len(ctx.dataset)}
            where.mkdir(parents=True, exist_ok=True)
            if (where / "status.json").is_file() and resume:
                ck = _read_checkpoint(where / "ckpt_best.pt", "--resume")
                load_state(ctx.model, ck["model"], "--resume")
                prev_state = ctx.model.state_dict()
                continue
            if D.is_main():
                atomic_write_json(where / "config.json", meta)
            result = train_stage(ctx, where, resume, progress and D.is_main())
            if distributed:
                torch.distributed.barrier()  # rank 0 has written ckpt_best
            ck = _read_checkpoint(where / "ckpt_best.pt", "best checkpoint")
            load_state(ctx.model, ck["model"], "best checkpoint")
            if not D.is_main():
                prev_state = ctx.model.state_dict()
                continue
            ctx.checkpoint = where / "ckpt_best.pt"
            val, vdrop = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            atomic_write_json(where / "eval_val.json", _clean({"model": val, "dropped_nonfinite": vdrop,
                                                               "best_epoch": ck["epoch"]}))
            test = evaluate_split(ctx, "test")
            atomic_write_json(where / "eval_test.json", _clean(test))
            atomic_write_bytes(where / "predictions_test.npz", npz_bytes(ctx.predictions))
            force_gif(ctx, where / "forces_test.gif")
            atomic_write_json(where / "status.json", {"complete": True,
                                                      "best_val": finite_or_none(result["best_val"]),
                                                      "best_epoch": ck["epoch"]})
            prev_state = ctx.model.state_dict()
    if not D.is_main():
        return None
    return json.loads((run_dir / "eval_test.json").read_text())


def evaluate_split(ctx: Context, split: str) -> dict:
    """The model and the baselines on ``split`` (same objects table and backbone as training)."""
    ds = ClipDataset(ctx.train.root, split, dataclasses.replace(ctx.config.data, reverse=False), objects=ctx.train.objects,
                     load_frames=not ctx.config.backbone.cache)
    ds.pseudo = ctx.train.pseudo  # the same labels, already read (pseudo-label replay baseline)
    _prepare(ds, ctx.config, ctx.train)
    table = _features(ctx.backbone, ctx.config, ds, progress=False)
    ctx.dataset, ctx.table = ds, table
    kept: dict = {}
    summary, dropped = evaluate_model(ctx.model, ds, table, ctx.backbone, ctx.sim, ctx.camera, keep=kept)
    ctx.predictions = {k: (np.array(v) if k == "ids" else np.concatenate(v)) for k, v in kept.items()}
    return {"split": split, "model": summary, "dropped_nonfinite": dropped,
            "baselines": evaluate_baselines(ds, ctx.sim, ctx.camera, ctx.train_contacts),
            "backbone": ctx.config.backbone.name, "backbone_digest": ctx.backbone.digest}


def load_for_evaluation(checkpoint, data, split: str) -> Context:
    """A Context for evaluating a checkpoint file (or a run directory's ckpt_best.pt) on ``split``."""
    path = Path(checkpoint)
    if path.is_dir():
        path = path / "ckpt_best.pt"
    ck = _read_checkpoint(path, "--checkpoint")
    cfg = C.LearnConfig.from_dict(ck["config"], where=f"{path}: config")
    meta_path = path.parent / "config.json"
    meta = read_json(meta_path, "run config") if meta_path.is_file() else {}
    if not isinstance(meta, dict):
        raise ForceoptError(f"{meta_path}: not a run's config.json (a {type(meta).__name__})")
    root = data if data is not None else meta.get("data_root")
    ctx = build(cfg, root, meta.get("pseudo_labels"), eval_split=split, progress=False)
    load_state(ctx.model, ck["model"], f"--checkpoint {path}")
    ctx.checkpoint = path
    return ctx
