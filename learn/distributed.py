"""Data-parallel training: ``torchrun --nproc_per_node N -m learn.train ...`` (gloo on CPU).

Every rank builds the same data and model (same seed, so the same initial weights), walks the same
global batch order, and takes its contiguous share of each global batch; DistributedDataParallel
averages the gradients, which for equal shares equals the gradient of the mean loss over the combined
batch. Only rank 0 writes files; evaluation runs on rank 0's unwrapped model.
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist


def world() -> tuple[int, int]:
    """(rank, world size) from torchrun's environment (0, 1 outside it)."""
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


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


def wrap(model: torch.nn.Module) -> torch.nn.Module:
    """DDP around ``model`` when distributed, else the model itself."""
    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        return torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=False)
    return model


def is_main() -> bool:
    return world()[0] == 0


def one_step(rank: int, size: int, indices: list[int], init_file: str, out: str) -> None:
    """One SGD step (lr 1, so the step *is* the gradient: Adam's first step would hide a scale error) of the tiny gt-cp model on the train clips ``indices`` (the global batch), shared over
    ``size`` gloo processes (``size`` = 1: no process group); rank 0 saves the parameters to ``out``.
    The check behind ``torchrun``: N processes take the same step as one on the combined batch."""
    from learn.config import preset
    from learn.data import collate
    from learn.features import batch_features
    from learn.losses import compute_loss
    from learn.train import build

    torch.set_num_threads(1)
    if size > 1:
        dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=size)
    ctx = build(preset("tiny", "gt-cp"), None, progress=False)
    net = wrap(ctx.model)
    before = {k: v.clone() for k, v in ctx.model.state_dict().items()}
    opt = torch.optim.SGD(ctx.model.parameters(), lr=1.0)
    batch = collate([ctx.train[j] for j in share(indices, rank, size)])
    pred = net(batch, batch_features(ctx.backbone, ctx.train_table, batch), ctx.sim)
    compute_loss(pred, batch, ctx.sim.objects, ctx.camera, "gt-cp", ctx.config.loss).total.backward()
    opt.step()
    if rank == 0:
        torch.save({"before": before, "after": ctx.model.state_dict()}, out)
    if size > 1:
        dist.barrier()
        dist.destroy_process_group()
