"""The check behind ``torchrun``: N gloo processes train as one process on the combined batch
(:mod:`learn.distributed`); the functions each process of ``tests/learn/test_learn_ddp.py`` runs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from learn.config import preset
from learn.distributed import gloo_group
from learn.training import build, train_stage, train_step


def one_step(rank: int, size: int, indices: list[int], init_file: str, out: str, mode: str = "gt-cp",
             force_head: str = "wrench") -> None:
    """One SGD step (lr 1, so the step *is* the gradient: Adam's first step would hide a scale error)
    of the tiny ``mode`` model through :func:`learn.training.train_step` on the train clips ``indices`` (the
    global batch), shared over ``size`` gloo processes (``size`` = 1: no process group); rank 0 saves the
    parameters before and after, and the step's logged numbers, to ``out``. The check behind
    ``torchrun``: N processes take the same step as one on the combined batch."""
    with gloo_group(rank, size, init_file):
        cfg = preset("tiny", mode)
        ctx = build(cfg.replace(model=dataclasses.replace(cfg.model, force_head=force_head)), None, progress=False)
        before = {k: v.clone() for k, v in ctx.model.state_dict().items()}
        opt = torch.optim.SGD(ctx.model.parameters(), lr=1.0)
        stats = train_step(ctx, opt, indices)
        if rank == 0:
            torch.save({"before": before, "after": ctx.model.state_dict(), "stats": stats}, out)


def train_epochs(rank: int, size: int, init_file: str, run_dir: str, epochs: int = 1) -> None:
    """:func:`learn.training.train_stage` of the tiny gt-cp model for ``epochs`` epochs (val after the
    last) into ``run_dir`` over ``size`` gloo processes (``size`` = 1: no process group): the check that
    a torchrun's ``metrics.jsonl`` is one process's (every clip, the same numbers)."""
    with gloo_group(rank, size, init_file):
        cfg = preset("tiny", "gt-cp")
        cfg = cfg.replace(train=dataclasses.replace(cfg.train, epochs=epochs, eval_every=epochs))
        train_stage(build(cfg, None, progress=False), Path(run_dir), resume=False, progress=False)
