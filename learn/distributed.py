"""Data-parallel training: ``torchrun --nproc_per_node N -m learn.train ...`` (gloo on CPU).

Every rank builds the same data and model (same seed, so the same initial weights), walks the same
global batch order, and takes its contiguous share of each global batch. A step is the step of one
process on the combined batch (issue 9, issue 24 section 5): each loss term is the rank's *sum* over
its clips divided by the *global* count of clips that count (:func:`global_sum`), and the gradients are
summed over the ranks (:func:`sum_gradients`). DistributedDataParallel is not used: it averages
per-rank gradients, which is the global mean only when every share holds as many counted clips (51
demo clips in batches of 16 end with a batch of 3, shared 1 + 2), and it needs every rank to run a
backward, which a rank with an empty share cannot. Logged numbers are summed over the ranks too
(:func:`sum_floats`), so they cover the whole split. Only rank 0 writes files.

Left: random draws (dropout, colour jitter, the authors' FD signs) come from each rank's copy of one
seeded stream, for its own share, so they are not the draws one process makes (while the shares are
equal, clip j of every share gets the same ones), and a checkpoint keeps rank 0's stream only, so a
resumed run's other ranks draw anew. Keying them by the clip needs the model's dropout rewritten. A
run with any of them says so on stderr (:func:`rank_drawn_randomness`).
"""

from __future__ import annotations

import contextlib
import os

import torch
import torch.distributed as dist


def world() -> tuple[int, int]:
    """(rank, world size) from torchrun's environment (0, 1 outside it)."""
    return int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))


def init_if_needed() -> bool:
    """Start the gloo process group when launched by torchrun; True if distributed."""
    rank, size = world()
    if size <= 1:
        return False
    from learn.lifetime import exit_with_parent

    exit_with_parent()  # a killed torchrun takes its workers with it (issue 24 section 2)
    if not dist.is_initialized():
        dist.init_process_group("gloo", rank=rank, world_size=size)
    return True


def share(indices: list[int], rank: int, size: int) -> list[int]:
    """This rank's contiguous share of a global batch's indices (shares differ by at most one)."""
    n = len(indices)
    lo, hi = rank * n // size, (rank + 1) * n // size
    return indices[lo:hi]


def distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def global_sum(x: torch.Tensor) -> torch.Tensor:
    """``x`` summed over the ranks (a new tensor; ``x`` itself outside a process group). No gradient
    flows through it: it is for counts, which are constants of the loss."""
    if not distributed():
        return x
    y = x.detach().clone()
    dist.all_reduce(y, op=dist.ReduceOp.SUM)
    return y


def sum_floats(values: list[float]) -> list[float]:
    """Python floats summed over the ranks, in float64 (NaN stays NaN: a term no rank computes)."""
    if not distributed():
        return list(values)
    return global_sum(torch.tensor(values, dtype=torch.float64)).tolist()


def sum_gradients(model: torch.nn.Module) -> None:
    """Sum every trainable parameter's gradient over the ranks, in one flat all-reduce. A parameter no
    rank has a gradient for (a part the mode leaves out) keeps ``None``, so Adam skips it as one
    process would; a rank without the gradient (one with no clip) adds zero."""
    if not distributed():
        return
    params = [p for p in model.parameters() if p.requires_grad]
    # one buffer in the parameters' dtype (all float32 here; torch.cat refuses a mix), presence last
    have = torch.tensor([float(p.grad is not None) for p in params], dtype=params[0].dtype)
    flat = torch.cat([(torch.zeros_like(p) if p.grad is None else p.grad).reshape(-1) for p in params] + [have])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    have, off = flat[-len(params):], 0
    for i, p in enumerate(params):
        n = p.numel()
        p.grad = flat[off:off + n].view_as(p).clone() if have[i] > 0 else None
        off += n


def rank_drawn_randomness(cfg) -> list[str]:
    """The parts of ``cfg``'s training step that draw random numbers per clip from the torch generator
    (or the simulator's), which every rank seeds alike and draws for its own share: under torchrun these
    draws are not one process's, so its steps equal one process's in distribution, not draw for draw.
    Empty for the tiny preset (no dropout, cached features, exact gradients)."""
    parts = []
    if cfg.model.dropout > 0:
        parts.append(f"dropout {cfg.model.dropout:g}")
    if cfg.data.jitter > 0 and not cfg.backbone.cache:
        parts.append(f"colour jitter {cfg.data.jitter:g}")
    if cfg.sim.grad == "authors":
        parts.append("--grad authors (random FD signs)")
    return parts


def is_main() -> bool:
    return world()[0] == 0


@contextlib.contextmanager
def gloo_group(rank: int, size: int, init_file: str):
    """The checks' process: one torch thread (both sides alike; restored for the caller's process) and,
    for ``size`` > 1, rank ``rank`` of a gloo group through ``init_file``, left together at the end."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if size > 1:
            os.environ.update(RANK=str(rank), WORLD_SIZE=str(size))  # what torchrun sets; world() reads it
            dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=size)
        yield
        if size > 1:
            dist.barrier()
            dist.destroy_process_group()
    finally:
        torch.set_num_threads(threads)
