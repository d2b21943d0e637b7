"""glibc heap tuning for the processes that make and drop large numpy temporaries each tick.

The plant's per-tick diagnostics allocate and free arrays of a few hundred kB (the (N, M)
products of :func:`plant.truth.true_owner`, the cells of every command) on a Zenoh callback
thread.  glibc gives a freed heap top larger than ``M_TRIM_THRESHOLD`` (128 kB by default)
back to the kernel at once — ``madvise(MADV_DONTNEED)`` in the thread's arena — so the next
tick faults the same pages in again: measured here ~100 minor page faults per tick in the
plant at N = 16, and ``true_owner`` at 282 µs per tick instead of 79 (``bench/bench_cores.py``
prints both).  Raising the trim and mmap thresholds keeps freed memory for reuse instead, at
most :data:`KEEP_BYTES` per arena.  The agents do not need it (no large temporaries).
"""

from __future__ import annotations

import ctypes

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
KEEP_BYTES = 32 << 20
"""Freed memory kept per arena, and the size below which blocks come from the heap (bytes;
32 MiB is the largest mmap threshold 64-bit glibc accepts)."""
GLIBC_DEFAULT = 128 << 10
"""glibc's initial value of both thresholds (bytes)."""


def keep_freed_memory(limit: int = KEEP_BYTES) -> bool:
    """Set glibc's trim and mmap thresholds to ``limit`` bytes for this process (and the
    children it forks later); False where the C library has no ``mallopt`` (not glibc)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(M_TRIM_THRESHOLD, limit)) and bool(mallopt(M_MMAP_THRESHOLD, limit))
