"""
The C allocator's settings for training on a CPU.

One update of the set encoders allocates and frees tensors of a few MB each (the slot embeddings of every agent in
the minibatch, their pools and gradients). glibc's ``malloc`` serves blocks that large with fresh ``mmap`` pages or
trims them off the top of its heap once freed, so the next update's tensors fault in new zeroed pages, and the
elementwise operations of the update spend much of their time in the kernel. :func:`retain_freed_memory` raises
glibc's mmap threshold to its largest value and its trim threshold above it: freed blocks stay in the process and
the next tensors reuse them. The results are the same bit for bit; a process keeps the memory of its largest
update after it. ``MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=1073741824`` in the environment does the
same for a process from its start.
"""

from __future__ import annotations

import ctypes
import sys

#: glibc's ``mallopt`` parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: The largest mmap threshold glibc takes on a 64-bit system (``DEFAULT_MMAP_THRESHOLD_MAX``, 32 MiB)
MMAP_THRESHOLD = 32 * 1024 * 1024
#: Free memory at the heap's top that glibc keeps rather than returns to the system (1 GiB)
TRIM_THRESHOLD = 1024 * 1024 * 1024


def retain_freed_memory() -> bool:
    """
    Keep freed memory in this process for the next allocations (glibc's ``malloc``; elsewhere nothing changes).

    It is a setting of the whole process: the experiments' runner applies it in the processes that train. Call it
    once in a training script of your own.

    :return: whether the settings were applied (False off Linux, or with a C library without ``mallopt``, e.g. musl)
    """
    if not sys.platform.startswith("linux"):
        return False
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is None:
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
