"""A worker's life is its launcher's: when the process that started it dies, the worker dies too.

``torchrun``'s workers are children of its agent; killed (SIGKILL, a closed terminal), the agent cannot
stop them, and they used to train on to the end, writing the run folder. Linux's ``PR_SET_PDEATHSIG``
has the kernel send them SIGTERM instead (Python's default for it: exit at once; every file the run
writes is atomic, so the folder stays a resumable unfinished run). Elsewhere this is a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def exit_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies; True where it could. A
    parent that has already gone (re-parented to init before the call) ends this process now."""
    if not sys.platform.startswith("linux"):
        return False
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent died before the request took effect
        os.kill(os.getpid(), sig)
    return True
