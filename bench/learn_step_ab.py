"""Before/after of the learn speed work in ONE process (the machine is shared: compare only within a run).

``python bench/learn_step_ab.py --data DIR [--objects NAME] [--threads 2] [--rounds 4]
[--variants main,after]`` alternates training batches of the paper preset's joint
model between variants of the forward, on the same data and weights, and prints one JSON object with the
median wall and CPU seconds per batch of each (and the minor page faults), the ratio of the last variant
to the first, and the load average before and after. Variants:

- ``reference``: the forward before the first speed work (``tests/learn/test_learn_speed.reference_forward``:
  per-tower convs, one LSTM after the other) with foreach Adam;
- ``main``: the forward of commit 48a17b0 (``test_learn_speed.main_forward``: one mkldnn conv, the
  standardisation as its own float32 pass, ``torch.lstm`` on [frame, pose]) fed float32 features as that
  commit's ``batch_features`` gave them, with fused Adam;
- ``after``: the current forward on the cache's float16 rows, with fused Adam.

Each batch is timed from the feature gather to the optimiser step.
"""

import argparse
import dataclasses
import json
import os
import resource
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
    p.add_argument("--variants", default="main,after")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    from test_learn_speed import main_forward, reference_forward

    from learn import config as C
    from learn.data import collate
    from learn.features import batch_features
    from learn.losses import compute_loss
    from learn.training import build, make_optimizer

    cfg = C.preset("paper", "joint")
    cfg = cfg.replace(data=dataclasses.replace(cfg.data, objects=tuple(o for o in a.objects.split(",") if o)))
    ctx = build(cfg, a.data, progress=False)
    model, table = ctx.model, ctx.train_table

    def f32(b):  # the batch_features of commit 48a17b0
        return table[b.frame_index].float()

    def f16(b):  # today's batch_features: the cache's float16 rows
        return batch_features(ctx.backbone, table, b)

    known = {"reference": (lambda b: reference_forward(model, b, f32(b), ctx.sim),
                           lambda: torch.optim.Adam(model.parameters(), lr=1e-3)),
             "main": (lambda b: main_forward(model, b, f32(b), ctx.sim), lambda: make_optimizer(model, 1e-3)),
             "after": (lambda b: model(b, f16(b), ctx.sim), lambda: make_optimizer(model, 1e-3))}
    names = [v for v in a.variants.split(",") if v]
    variants = {k: (known[k][0], known[k][1]()) for k in names}
    model.train()
    bs, i = 64, 0
    res = {k: {"wall": [], "cpu": [], "faults": []} for k in variants}
    load0 = os.getloadavg()[0]
    for r in range(a.rounds + 1):  # round 0 warms up every variant
        for k, (fwd, opt) in (variants.items() if r % 2 == 0 else reversed(variants.items())):
            rows = [(i * bs + j) % len(ctx.train) for j in range(bs)]
            i += 1
            batch = collate([ctx.train[j] for j in rows])
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            t, c = time.perf_counter(), time.process_time()
            pred = fwd(batch)
            terms = compute_loss(pred, batch, ctx.sim.objects, ctx.camera, cfg.mode, cfg.loss)
            opt.zero_grad()
            terms.total.backward()
            opt.step()
            if r:
                res[k]["wall"].append(time.perf_counter() - t)
                res[k]["cpu"].append(time.process_time() - c)
                res[k]["faults"].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    out = {"threads": a.threads, "rounds": a.rounds, "load_average_1min": [load0, os.getloadavg()[0]],
           "train_clips": len(ctx.train),
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    for k, d in res.items():
        out[k] = {"seconds_per_batch": st.median(d["wall"]), "cpu_seconds_per_batch": st.median(d["cpu"]),
                  "minor_faults_mb_per_batch": st.median(d["faults"]) * resource.getpagesize() / 2 ** 20}
    first, last = names[0], names[-1]
    out["ratio_wall"] = out[last]["seconds_per_batch"] / out[first]["seconds_per_batch"]
    out["ratio_cpu"] = out[last]["cpu_seconds_per_batch"] / out[first]["cpu_seconds_per_batch"]
    print(json.dumps(out, sort_keys=True))


if __name__ == "__main__":
    main()
