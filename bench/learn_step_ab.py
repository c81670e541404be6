"""Before/after of the learn speed work in ONE process (the machine is shared: compare only within a run).

``python bench/learn_step_ab.py --data DIR [--objects NAME] [--threads 2] [--rounds 4]`` alternates
training batches of the paper preset's joint model between the pre-change forward
(``tests/learn/test_learn_speed.reference_forward``: per-tower convs, one LSTM after the other) with
foreach Adam, and the current forward with fused Adam, on the same data and weights; prints one JSON
object with the median wall and CPU seconds per batch of each and their ratio.
"""

import argparse
import dataclasses
import json
import os
import statistics as st
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "learn"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None)
    p.add_argument("--objects", default="")
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--rounds", type=int, default=4)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    from test_learn_speed import reference_forward

    from learn import config as C
    from learn.data import collate
    from learn.features import batch_features
    from learn.losses import compute_loss
    from learn.train import build, make_optimizer

    cfg = C.preset("paper", "joint")
    cfg = cfg.replace(data=dataclasses.replace(cfg.data, objects=tuple(o for o in a.objects.split(",") if o)))
    ctx = build(cfg, a.data, progress=False)
    model = ctx.model
    variants = {"before": (lambda b, f: reference_forward(model, b, f, ctx.sim),
                           torch.optim.Adam(model.parameters(), lr=1e-3)),
                "after": (lambda b, f: model(b, f, ctx.sim), make_optimizer(model, 1e-3))}
    model.train()
    bs, i = 64, 0
    res = {k: {"wall": [], "cpu": []} for k in variants}
    for r in range(a.rounds + 1):  # round 0 warms up both
        for k, (fwd, opt) in (variants.items() if r % 2 == 0 else reversed(variants.items())):
            rows = [(i * bs + j) % len(ctx.train) for j in range(bs)]
            i += 1
            batch = collate([ctx.train[j] for j in rows])
            t, c = time.perf_counter(), time.process_time()
            pred = fwd(batch, batch_features(ctx.backbone, ctx.train_table, batch))
            terms = compute_loss(pred, batch, ctx.sim.objects, ctx.camera, cfg.mode, cfg.loss)
            opt.zero_grad()
            terms.total.backward()
            opt.step()
            if r:
                res[k]["wall"].append(time.perf_counter() - t)
                res[k]["cpu"].append(time.process_time() - c)
    out = {"threads": a.threads, "rounds": a.rounds, "load_average_1min": os.getloadavg()[0],
           "train_clips": len(ctx.train)}
    for k, d in res.items():
        out[k] = {"seconds_per_batch": st.median(d["wall"]), "cpu_seconds_per_batch": st.median(d["cpu"])}
    out["ratio_wall"] = out["after"]["seconds_per_batch"] / out["before"]["seconds_per_batch"]
    print(json.dumps(out, sort_keys=True))


if __name__ == "__main__":
    main()
