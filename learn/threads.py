"""How many intra-op threads torch uses, chosen once at a command's entry point (issue 24 §4).

torch's default is one thread per core, whether or not the cores are free. A tiny model's ops are too
small to split (a 16 × 64 LSTM step is microseconds of work), and on a loaded machine each op is an
OpenMP region that waits for its slowest, descheduled thread: tiny training on a busy 2-core machine
took 5.5× the wall time on 2 threads that it took on 1. So the count is the smaller of what the work
can use (one thread per :data:`WORK_PER_THREAD` multiply-adds of the widest per-step op) and the cores
free now (this process's CPU affinity less the 1-minute load average), at least 1.

Override: ``--threads N``, or ``OMP_NUM_THREADS=N`` in the environment (torch reads it itself and this
module then leaves torch's setting alone; torchrun sets it to 1 per worker).
"""

from __future__ import annotations

import os

import torch

from forceopt.errors import ForceoptError

# Multiply-adds per thread before splitting pays: ~0.1-0.3 ms of one core, against OpenMP's ~10 µs
# fork/join and its stall when one team thread is descheduled.
WORK_PER_THREAD = 1 << 20

HELP = ("torch intra-op threads (default: chosen from the model's size and the cores free now, "
        "tiny -> 1; OMP_NUM_THREADS=N in the environment also overrides)")


def step_work(batch_size: int, hidden: int) -> int:
    """Multiply-adds of the widest per-step op: an LSTM step's gate product, batch × 4·hidden × hidden."""
    return batch_size * 4 * hidden * hidden


def free_cores() -> int:
    """Cores this process may run on, less the 1-minute load average (rounded), at least 1."""
    cores = len(os.sched_getaffinity(0))
    return max(1, min(cores, round(cores - os.getloadavg()[0])))


def choose(work: int, free: int) -> int:
    """Threads for ``work`` multiply-adds per op with ``free`` cores free: in [1, free]."""
    return max(1, min(free, work // WORK_PER_THREAD))


def check(threads: int | None) -> None:
    if threads is not None and threads < 1:
        raise ForceoptError(f"--threads: must be >= 1, got {threads}")


def apply(threads: int | None, batch_size: int, hidden: int) -> int:
    """Set torch's intra-op threads for a command: ``threads`` (the flag) if given, else torch's own
    reading of ``OMP_NUM_THREADS`` if set, else :func:`choose`. Returns the count in use."""
    check(threads)
    if threads is None and os.environ.get("OMP_NUM_THREADS"):
        return torch.get_num_threads()
    torch.set_num_threads(threads or choose(step_work(batch_size, hidden), free_cores()))
    return torch.get_num_threads()
