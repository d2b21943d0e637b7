#!/usr/bin/env python3
"""The plant's ground truth on a thread, in this fresh process, under one heap setting.

    python -m bench.heap_probe default|keep N

Prints JSON: minor page faults and CPU µs per call of :func:`diffmas.world.voronoi.nearest_owner` for N
robots on the paper's 841 sensors, after a warm-up, on a thread as in the plant node
(glibc gives each thread its own arena).  ``default``: glibc's own, adaptive thresholds;
``keep``: :func:`diffmas.runs.heap.keep_freed_memory` first (``"unsupported"`` if this C
library has no ``mallopt``).  A fresh process, because any ``mallopt`` call ends glibc's
adaptation for good.  Used by ``bench/bench_cores.py`` and ``tests/diffmas/test_heap.py``.
"""

from __future__ import annotations

import json
import resource
import sys
import threading
import time

import numpy as np

from diffmas.plant.grid import Grid
from diffmas.runs.heap import keep_freed_memory
from diffmas.world.voronoi import nearest_owner


def probe(n: int, calls: int = 100, warm: int = 20) -> dict[str, float]:
    sensors, rng, out = Grid(30).nodes, np.random.default_rng(1), {}
    live = list(range(n))

    def work() -> None:
        for _ in range(warm):
            nearest_owner(sensors, rng.random((n, 2)), live)
        f0, c0 = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt, time.thread_time()
        for _ in range(calls):
            nearest_owner(sensors, rng.random((n, 2)), live)
        out["faults"] = (resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - f0) / calls
        out["us"] = (time.thread_time() - c0) / calls * 1e6

    t = threading.Thread(target=work)
    t.start()
    t.join()
    return out


def main() -> int:
    mode, n = sys.argv[1], int(sys.argv[2])
    if mode == "keep" and not keep_freed_memory():
        print(json.dumps("unsupported"))
        return 0
    print(json.dumps(probe(n)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
