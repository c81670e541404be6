"""Data parallel with 2 CPU processes (gloo): the same step as one process on the combined batch, and
metrics that cover the whole split (issue 9, issue 24 section 5)."""

from __future__ import annotations

import json

import pytest
import torch
import torch.multiprocessing as mp

from learn.ddp_check import one_step, train_epochs
from learn.distributed import share


def test_shares_cover_the_batch_once():
    idx = list(range(11))
    assert [i for r in range(3) for i in share(idx, r, 3)] == idx
    assert [share([7], r, 2) for r in range(2)] == [[], [7]]  # fewer clips than ranks: one share is empty


@pytest.mark.parametrize("mode, indices, head", [
    # the paper's per-finger head: every layer's gradient is non-zero at the first step
    ("gt-cp", [0, 7, 20, 33, 40, 45, 12, 49], "paper"),  # equal shares of 4, both demo objects in each
    ("joint", [0, 33, 45], "paper"),  # shares of 1 and 2, as the demo's last batch (51 = 3·16 + 3):
                                      # averaging the two ranks' means weighs clip 0 by 1/2, not 1/3
    ("gt-cp", [33], "paper"),  # rank 0's share is empty: it adds nothing but joins every all-reduce
    # the default head: its zero last layer (the static hold at init) is all the first step moves
    ("joint", [0, 33, 45], "wrench"),
])
def test_two_processes_take_the_same_step_as_one(tmp_path, mode, indices, head):
    one_step(0, 1, indices, "", str(tmp_path / "single.pt"), mode, head)
    mp.spawn(one_step, args=(2, indices, str(tmp_path / "pg"), str(tmp_path / "ddp.pt"), mode, head), nprocs=2,
             join=True)
    a = torch.load(tmp_path / "single.pt")
    b = torch.load(tmp_path / "ddp.pt")
    assert a["stats"]["used"] == b["stats"]["used"] == len(indices)
    # the logged loss is the combined batch's: float64 sums of float32 terms, rounding ~1e-7 relative
    assert b["stats"]["loss"] == pytest.approx(a["stats"]["loss"], rel=1e-5)
    moved = 0
    for k in a["after"]:
        assert torch.equal(a["before"][k], b["before"][k]), k  # same seed, same initial weights
        step_a, step_b = a["after"][k] - a["before"][k], b["after"][k] - b["before"][k]
        # SGD with lr 1: the step is the float32 gradient. Its two sides sum the same per-clip terms in
        # another order (and batched BLAS rounds per batch size), so they agree to float32 rounding
        # (eps 1.2e-7) of sums with cancellation: 1e-4 relative, or 1e-5 of the tensor's largest entry.
        # The step is read as after − before, so each side is also rounded to the parameter's ulp: 2 ulps
        # of its largest entry. A wrong weighting of the clips (1/2 vs 1/3) is a percent-level difference.
        scale = float(step_a.abs().max())
        ulp = torch.finfo(torch.float32).eps * float(a["before"][k].abs().max())
        assert torch.allclose(step_a, step_b, rtol=1e-4, atol=1e-5 * scale + 2 * ulp), \
            (k, float((step_a - step_b).abs().max()), scale)
        moved += int(scale > 1e-6)
    # joint with the wrench head: the decoder's last Linear and the CP tower (through the contacts)
    assert moved > (1 if head == "wrench" else 5), moved


def _rows(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_two_process_metrics_cover_the_whole_split_as_one_process(tmp_path):
    """One epoch of tiny gt-cp (4 Adam steps, the last on 3 clips), then val: metrics.jsonl is the same
    row with 1 and 2 processes, counting all 51 train clips (not rank 0's 25) and all 17 val clips."""
    train_epochs(0, 1, "", str(tmp_path / "one"))
    mp.spawn(train_epochs, args=(2, str(tmp_path / "pg"), str(tmp_path / "two")), nprocs=2, join=True)
    (one,), (two,) = _rows(tmp_path / "one"), _rows(tmp_path / "two")
    assert one["clips"] == two["clips"] == 51 and one["val_clips"] == two["val_clips"] == 17
    assert one["dropped_nonfinite"] == two["dropped_nonfinite"] == 0
    for k in ("train_loss", "train_kp", "val_kp_px", "val_rotation", "val_translation_m", "val_net_force_N"):
        # float32 rounding through 4 Adam steps and a 10-frame rollout: observed ~1e-7 relative; the
        # half-batch metrics or a misweighted step (before issue 24) differed by > 1 %
        assert two[k] == pytest.approx(one[k], rel=1e-4), (k, one[k], two[k])


def test_per_rank_random_draws_are_named():
    """What torchrun cannot match draw for draw is said (learn.distributed's docstring): none in tiny."""
    import dataclasses

    from learn.config import preset
    from learn.distributed import rank_drawn_randomness

    tiny = preset("tiny", "gt-cp")
    assert rank_drawn_randomness(tiny) == []
    assert rank_drawn_randomness(preset("paper", "gt-cp")) == ["dropout 0.3"]
    authors = tiny.replace(sim=dataclasses.replace(tiny.sim, grad="authors"))
    assert rank_drawn_randomness(authors) == ["--grad authors (random FD signs)"]
