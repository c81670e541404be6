"""Keep freed heap memory in the process instead of handing it back to the kernel (glibc only).

Why: a paper-width training step allocates and frees some 500 MB of tensors (features, gates, their
gradients). glibc serves blocks above its mmap threshold with fresh ``mmap`` pages and trims the heap
when its free top grows past the trim threshold, so every step pays a page fault per 4 KiB touched
(≈ 450 MB of minor faults per step, ~7 % of a one-thread step's CPU time, measured). Raising the mmap
threshold to glibc's maximum (32 MiB) and never trimming lets the next step reuse the same pages. The
peak resident memory is what it was (the heap keeps its high-water mark, which the step reaches anyway);
memory is not returned between steps. The same thing PyTorch's CPU tuning guide gets from jemalloc or
tcmalloc, without preloading a library.

:func:`keep_freed_memory` is process-wide (mallopt's settings) and idempotent; it keeps no state of its
own and does nothing where there is no glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's ceiling on 64-bit (4 MiB · sizeof(long))
TRIM_THRESHOLD = 2 ** 31 - 1  # mallopt takes a C int: trim only past 2 GiB of free heap top, i.e. never here
TOP_PAD = 256 * 1024 * 1024  # grow the heap in large steps (address space; pages count only once touched)


def keep_freed_memory() -> bool:
    """Set glibc's mmap threshold to its maximum, turn heap trimming off and grow the heap in 256 MiB
    steps (without the last, freed blocks were reused less: 30 MB of faults per repeat of a 24 MB
    allocation pattern instead of none); True if it took effect. Calling it again sets the same values."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others: no mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return all(mallopt(k, v) for k, v in ((M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX),
                                          (M_TRIM_THRESHOLD, TRIM_THRESHOLD), (M_TOP_PAD, TOP_PAD)))
