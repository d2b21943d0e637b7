"""glibc heap tuning for the processes that make and drop large numpy temporaries each tick.

The plant's per-tick diagnostics allocate and free arrays of ~100 kB to ~0.5 MB (the (N, M)
products of :func:`diffmas.world.voronoi.nearest_owner`, the cells of every command) on a Zenoh callback
thread.  glibc gives a freed heap top larger than ``M_TRIM_THRESHOLD`` (128 kB until it
adapts) back to the kernel at once — ``madvise(MADV_DONTNEED)`` in the thread's arena — so
the next tick faults the same pages in again.  Its adaptation only follows blocks big enough
to be mmapped: at N = 16 the ~100 kB temporaries stay below that, so the plant takes minor
page faults every tick and ``nearest_owner`` several times its CPU (``bench/bench_cores.py``
prints both settings, each in a fresh process; docs/performance.md).  Raising the trim
and mmap thresholds together keeps freed memory for reuse instead, at most
:data:`KEEP_BYTES` above each arena's peak.  Both must be set: setting either one turns
glibc's adaptation off, and a trim threshold alone would leave the mmap threshold fixed at
128 kB, mapping and unmapping N = 81's half-megabyte temporaries every tick.  The agents do
not need it (no large temporaries).
"""

from __future__ import annotations

import ctypes

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
KEEP_BYTES = 32 << 20
"""Freed memory kept per arena, and the size below which blocks come from the heap (bytes;
32 MiB is the ceiling glibc itself lets its adaptive mmap threshold reach on 64-bit)."""


def keep_freed_memory(limit: int = KEEP_BYTES) -> bool:
    """Set glibc's trim and mmap thresholds to ``limit`` bytes for this process (and the
    children it forks later); False if the C library has no ``mallopt`` (not glibc) or
    refused either value."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):  # TypeError: no CDLL(None) on Windows
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    trim = mallopt(M_TRIM_THRESHOLD, limit)
    mmap = mallopt(M_MMAP_THRESHOLD, limit)
    return bool(trim) and bool(mmap)
