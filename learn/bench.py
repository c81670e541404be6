"""``python -m learn.bench --json``: how fast learn runs here, as one JSON object.

- ``features``: backbone images/s (224², batch 16, frozen, no grad) per backbone;
- ``epoch``: seconds of one training epoch (forward + backward + Adam over every train clip) in a mode on
  a dataset (default: joint on the embedded demo data with the ``paper`` preset's widths, cached
  features, ``--grad exact``), extrapolated from ``--batches`` batches when given (after ``--warmup``
  untimed ones), with the CPU seconds and the forward / backward / optimiser split; the same with
  ``--grad central`` (FD-PyBullet) if ``--central`` (also with its rollouts over ``--fd-workers N``
  processes when given);
- ``peak_rss_mb``: the process's peak resident memory.
Compare numbers only within one run (the machine is shared).
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import sys
import time

import torch

from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.errors import ForceoptError
from learn import config as C


def bench_features(paths, name: str, n: int = 32) -> float:
    from learn.backbone import Backbone
    from learn.data import load_frame

    bb = Backbone(C.BackboneConfig(name=name))
    x = torch.stack([load_frame(p, 224) for p in (paths * (n // len(paths) + 1))[:n]])
    bb.features(x[:2])  # warm-up
    t = time.perf_counter()
    for i in range(0, n, 16):
        bb.features(x[i:i + 16])
    return n / (time.perf_counter() - t)


def bench_epoch(cfg: C.LearnConfig, data, batches: int | None, warmup: int = 0) -> dict:
    """Seconds per training batch (wall, and this process's CPU seconds, with the forward / backward /
    optimiser split) over ``batches`` batches (all: None) after ``warmup`` untimed ones, and the epoch
    they project to."""
    from learn.data import collate
    from learn.features import batch_features
    from learn.losses import compute_loss
    from learn.training import build, make_optimizer

    ctx = build(cfg, data, progress=False)
    opt = make_optimizer(ctx.model, cfg.train.lr)
    ctx.model.train()
    bs = cfg.train.batch_size
    n_total = (len(ctx.train) + bs - 1) // bs
    warmup = min(warmup, max(0, n_total - 1))
    n = n_total - warmup if batches is None else min(batches, n_total - warmup)
    if batches is not None and n < batches:  # say so: the JSON's batches_timed is then not what was asked
        print(f"learn.bench: warning: --batches {batches}: the train split has {n_total} batch(es) of {bs} "
              f"({len(ctx.train)} clips), so {n} are timed after {warmup} warm-up", file=sys.stderr)
    split = {"forward": 0.0, "backward": 0.0, "step": 0.0}
    wall = cpu = 0.0
    for i in range(warmup + n):
        batch = collate([ctx.train[j] for j in range(i * bs, min(len(ctx.train), (i + 1) * bs))])
        t0, c0 = time.perf_counter(), time.process_time()
        pred = ctx.model(batch, batch_features(ctx.backbone, ctx.train_table, batch), ctx.sim)
        terms = compute_loss(pred, batch, ctx.sim.objects, ctx.camera, cfg.mode, cfg.loss)
        t1 = time.perf_counter()
        opt.zero_grad()
        terms.total.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        if i >= warmup:
            wall += t3 - t0
            cpu += time.process_time() - c0
            for k, dt in zip(split, (t1 - t0, t2 - t1, t3 - t2)):
                split[k] += dt
    return {"mode": cfg.mode, "grad": cfg.sim.grad, "train_clips": len(ctx.train), "batch_size": bs,
            "batches_requested": batches, "batches_timed": n, "warmup_batches": warmup,
            "objects": list(cfg.data.objects) or "all",
            "fd_workers": cfg.sim.fd_workers,
            "seconds_per_batch": wall / n, "cpu_seconds_per_batch": cpu / n,
            "seconds_per_batch_split": {k: v / n for k, v in split.items()},
            "seconds_per_epoch": wall / n * n_total,
            "trainable_params": sum(p.numel() for p in ctx.model.parameters() if p.requires_grad),
            "threads": torch.get_num_threads(), "load_average_1min": os.getloadavg()[0]}


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m learn.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None)
    p.add_argument("--preset", default="paper")
    p.add_argument("--mode", default="joint")
    p.add_argument("--objects", default=None, help="comma-separated object names (default: all)")
    p.add_argument("--batches", type=int, default=None, help="time this many batches (>= 1) and extrapolate")
    p.add_argument("--warmup", type=int, default=1, help="untimed batches first (with --batches), >= 0")
    p.add_argument("--central", action="store_true", help="also time --grad central (FD-PyBullet)")
    p.add_argument("--fd-workers", type=int, default=0,
                   help="with --central: also time it with the rollouts over N worker processes")
    p.add_argument("--no-efficientnet", action="store_true")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    return run_guarded("learn.bench", lambda: _bench(args))


def _bench(args) -> int:
    for flag, value, least in (("--batches", args.batches, 1), ("--warmup", args.warmup, 0),
                               ("--fd-workers", args.fd_workers, 0)):
        if value is not None and value < least:
            raise ForceoptError(f"{flag}: must be a whole number >= {least}, got {value}")
    if args.fd_workers and not args.central:
        raise ForceoptError("--fd-workers: times --grad central's rollouts, so it needs --central")
    from learn.data import ClipDataset

    objects = tuple(o for o in (args.objects or "").split(",") if o)
    ds = ClipDataset(args.data, "train", C.DataConfig(objects=objects), load_frames=False)
    cfg = C.preset(args.preset, args.mode)  # a bad preset or mode is refused before the timing
    cfg = cfg.replace(data=dataclasses.replace(cfg.data, objects=objects))
    out = {"features_images_per_s": {"resnet18": bench_features(ds.frame_paths, "resnet18")}}
    if not args.no_efficientnet:
        out["features_images_per_s"]["efficientnet_lite0"] = bench_features(ds.frame_paths,
                                                                            "efficientnet_lite0")
    warm = args.warmup if args.batches is not None else 0
    out["epoch"] = [bench_epoch(cfg, args.data, args.batches, warm)]
    if args.central:
        cen = cfg.replace(sim=dataclasses.replace(cfg.sim, grad="central"))
        out["epoch"].append(bench_epoch(cen, args.data, args.batches, warm))
        if args.fd_workers > 0:
            cen = cen.replace(sim=dataclasses.replace(cen.sim, fd_workers=args.fd_workers))
            out["epoch"].append(bench_epoch(cen, args.data, args.batches, warm))
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["data"] = str(ds.root)
    print(json.dumps(out, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
