"""Paper-width joint training step (paper preset, batch 64, the embedded default data), variants
interleaved in one process, medians of wall and CPU seconds, minor-fault MB and system seconds per
step (issue 21's measurements).

``PYTHONPATH=. python bench/sim_core_step_ab.py --threads T --rounds R --variants A,B
[--keep-freed-memory]``. Variants: ``adjoint`` / ``autograd`` — the torch backend's backward, the
forces simulated in the world frame (the adjoint's only frame); ``towers`` / ``sequential`` — the
data's own frame, the towers' LSTMs at once (learn.concurrent) or one after the other.
``--keep-freed-memory`` applies learn.memory to the whole process first. Ran at commit fad2d5b
(the adjoint, learn.concurrent and learn.memory were removed after it: docs/notes.md).
"""
import argparse
import dataclasses
import json
import os
import resource
import statistics as st
import sys
import time

import torch

p = argparse.ArgumentParser()
p.add_argument("--threads", type=int, default=1)
p.add_argument("--rounds", type=int, default=4)
p.add_argument("--variants", default="adjoint,autograd")
p.add_argument("--keep-freed-memory", action="store_true")
p.add_argument("--objects", default="")
a = p.parse_args()
torch.set_num_threads(a.threads)
if a.keep_freed_memory:
    from learn.memory import keep_freed_memory
    keep_freed_memory()
from forceopt.sim import DifferentiableStep
from learn import config as C
from learn.data import collate
from learn.features import batch_features
from learn.losses import compute_loss
from learn.simulate import SimLayer
from learn.train import build, make_optimizer

cfg = C.preset("paper", "joint")
if a.objects:
    cfg = cfg.replace(data=dataclasses.replace(cfg.data, objects=tuple(a.objects.split(","))))
t0 = time.perf_counter()
ctx = build(cfg, None, progress=False)
print("build s", time.perf_counter() - t0, "frame", ctx.sim.sim_config.force_frame, file=sys.stderr)
model = ctx.model
names = a.variants.split(",")
sims = {}
for k in names:
    if k in ("adjoint", "autograd"):
        sc = dataclasses.replace(ctx.sim.sim_config, force_frame="world")
        s = SimLayer(cfg.sim, ctx.sim.objects, sc)
        s._grad_step = DifferentiableStep(grad="exact", backward=k)
        sims[k] = s
    else:
        sims[k] = ctx.sim
mcfg = {k: dataclasses.replace(model.cfg, parallel_towers=(k != "sequential")) for k in names}
opt = make_optimizer(model, 1e-3)
model.train()
bs, i = 64, 0
res = {k: {"wall": [], "cpu": [], "faults": [], "sys": []} for k in names}
load0 = os.getloadavg()[0]
for r in range(a.rounds + 1):
    for k in (names if r % 2 == 0 else names[::-1]):
        model.cfg = mcfg[k]
        rows = [(i * bs + j) % len(ctx.train) for j in range(bs)]
        i += 1
        batch = collate([ctx.train[j] for j in rows])
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        t, c = time.perf_counter(), time.process_time()
        pred = model(batch, batch_features(ctx.backbone, ctx.train_table, batch), sims[k])
        terms = compute_loss(pred, batch, sims[k].objects, ctx.camera, cfg.mode, cfg.loss)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        if r:
            res[k]["wall"].append(time.perf_counter() - t)
            res[k]["cpu"].append(time.process_time() - c)
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            res[k]["faults"].append((r1.ru_minflt - r0.ru_minflt) * 4096 / 2 ** 20)
            res[k]["sys"].append(r1.ru_stime - r0.ru_stime)
out = {"threads": a.threads, "rounds": a.rounds, "keep_freed_memory": a.keep_freed_memory,
       "load_average_1min": [load0, os.getloadavg()[0]], "train_clips": len(ctx.train)}
for k, d in res.items():
    out[k] = {"wall_median": st.median(d["wall"]), "cpu_median": st.median(d["cpu"]),
              "wall": [round(x, 3) for x in d["wall"]],
              "minor_fault_mb_median": st.median(d["faults"]), "sys_s_median": st.median(d["sys"])}
f, l = names[0], names[-1]
out["ratio_wall_last_over_first"] = out[l]["wall_median"] / out[f]["wall_median"]
out["ratio_cpu_last_over_first"] = out[l]["cpu_median"] / out[f]["cpu_median"]
print(json.dumps(out))
