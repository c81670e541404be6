"""torch's intra-op threads come from the work's size and the cores free (issue 24 §4): tiny training on
a loaded 2-core machine ran 5.5× slower on torch's default 2 threads than on 1."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from learn import config as C
from learn import threads as TH
from learn import train as T

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def keep_threads(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)  # .ci/run's second pass sets it
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _machine(monkeypatch, cores: int, load: float) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cores)))
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))


def test_the_count_follows_the_work_and_the_free_cores(monkeypatch):
    tiny, paper = (C.preset(p, "joint") for p in ("tiny", "paper"))
    w_tiny = TH.step_work(tiny.train.batch_size, tiny.model.hidden)
    w_paper = TH.step_work(paper.train.batch_size, paper.model.hidden)
    assert TH.choose(w_tiny, 16) == 1  # too small to split, however many cores
    _machine(monkeypatch, 2, 1.9)  # the loaded 2-core machine of the issue
    assert TH.free_cores() == 1 and TH.choose(w_paper, TH.free_cores()) == 1
    _machine(monkeypatch, 2, 0.1)
    assert TH.free_cores() == 2 and TH.choose(w_paper, TH.free_cores()) == 2
    _machine(monkeypatch, 16, 40.0)  # more load than cores: still one thread
    assert TH.free_cores() == 1
    _machine(monkeypatch, 16, 3.0)
    assert TH.choose(w_paper, TH.free_cores()) == 13


def test_flag_and_environment_override(keep_threads, monkeypatch):
    _machine(monkeypatch, 2, 0.0)
    assert TH.apply(None, 16, 64) == 1
    assert TH.apply(2, 16, 64) == 2  # --threads wins
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    torch.set_num_threads(2)
    assert TH.apply(None, 16, 64) == 2  # torch's own reading of OMP_NUM_THREADS is left alone
    with pytest.raises(Exception, match="--threads: must be >= 1"):
        TH.apply(0, 16, 64)


def test_learn_train_sets_the_threads_before_training(keep_threads, monkeypatch):
    _machine(monkeypatch, 2, 0.0)
    torch.set_num_threads(2)
    seen = []
    monkeypatch.setattr(T, "run", lambda *a, **k: seen.append(torch.get_num_threads()))  # returns None: no output
    assert T.main(["--mode", "gt-cp", "--preset", "tiny", "--no-progress"]) == 0
    assert T.main(["--mode", "gt-cp", "--preset", "tiny", "--threads", "2", "--no-progress"]) == 0
    assert seen == [1, 2]


def test_help_says_how_to_override_and_zero_is_refused():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for module in ("learn.train", "learn.experiments"):
        h = subprocess.run([sys.executable, "-m", module, "--help"], check=False, cwd=ROOT, env=env, capture_output=True,
                           text=True)
        assert h.returncode == 0 and "--threads" in h.stdout and "OMP_NUM_THREADS" in h.stdout
    r = subprocess.run([sys.executable, "-m", "learn.train", "--threads", "0"], check=False, cwd=ROOT, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == ["learn.train: error: --threads: must be >= 1, got 0"]
