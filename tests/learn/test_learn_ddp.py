"""DDP with 2 CPU processes (gloo) takes the same step as one process on the combined batch."""

from __future__ import annotations

import torch
import torch.multiprocessing as mp

from learn.distributed import one_step, share


def test_shares_cover_the_batch_once():
    idx = list(range(11))
    assert sum((share(idx, r, 3) for r in range(3)), []) == idx


def test_two_processes_take_the_same_step_as_one(tmp_path):
    indices = [0, 7, 20, 33, 40, 45, 12, 49]  # both demo objects in each share
    one_step(0, 1, indices, "", str(tmp_path / "single.pt"))
    mp.spawn(one_step, args=(2, indices, str(tmp_path / "pg"), str(tmp_path / "ddp.pt")), nprocs=2, join=True)
    a = torch.load(tmp_path / "single.pt")
    b = torch.load(tmp_path / "ddp.pt")
    moved = 0
    for k in a["after"]:
        assert torch.equal(a["before"][k], b["before"][k]), k  # same seed, same initial weights
        step_a, step_b = a["after"][k] - a["before"][k], b["after"][k] - b["before"][k]
        assert torch.allclose(step_a, step_b, rtol=1e-4, atol=1e-7), k
        moved += int(step_a.abs().max() > 1e-6)
    assert moved > 5
