"""Whole-tick arrays for the plant's accounting of the robots' commands (pure).

``diag/comm`` judges every robot's believed cell against the true one and ages every
neighbour it knows; done robot by robot this was ~80 small numpy calls per robot per
tick (N = 81: ~4 ms of the plant's CPU a tick).  These functions do each step for the
whole tick at once; the plant then sums and writes rows per robot in the same order, so
every figure is what the per-robot code gave.
"""

from __future__ import annotations

from itertools import chain
from typing import Sequence

import numpy as np


def unpack_cells(packed: Sequence[bytes], m: int) -> tuple[np.ndarray, np.ndarray]:
    """The cells robots packed with ``numpy.packbits`` over an m-sensor mesh.

    Returns ((V, m) bool, one row per well-formed cell in order; (K,) bool, which of
    the K payloads was one — the right length, ``(m + 7) // 8`` bytes)."""
    width = (m + 7) // 8
    ok = np.array([len(p) == width for p in packed], dtype=bool)
    good = [p for p, fine in zip(packed, ok.tolist()) if fine]
    if not good or width == 0:
        return np.zeros((len(good), m), dtype=bool), ok
    rows = np.frombuffer(b"".join(good), dtype=np.uint8).reshape(len(good), width)
    return np.unpackbits(rows, axis=1, count=m).astype(bool), ok


def cell_errors(cells: np.ndarray, owner: np.ndarray, agents: np.ndarray, cell_area: float) -> list[float]:
    """Area of (believed cell) Δ (true cell) per row: cells (V, m) bool, owner (m,) true
    owner id per sensor, agents (V,) whose cell each row is; differing sensors × h²."""
    if len(cells) == 0:
        return []
    wrong = np.count_nonzero(cells ^ (owner[None, :] == agents[:, None]), axis=1)
    return [float(w) * cell_area for w in wrong.tolist()]


def known_ages(seqs: Sequence[Sequence[int]], times: np.ndarray, tick: int, t: float) -> np.ndarray:
    """Age (s) at time ``t`` of every known neighbour, robots' lists concatenated.

    ``seqs``: per robot, the sequence numbers (= tick of sending) of what it knows;
    ``times`` (tick + 1,): simulated time of each tick so far.  A sequence number outside
    [0, tick] (a robot cannot know the future) counts as age 0."""
    flat = np.fromiter(chain.from_iterable(seqs), dtype=np.int64, count=sum(len(s) for s in seqs))
    flat = np.where((flat >= 0) & (flat <= tick), flat, tick)
    return np.maximum(t - times[flat], 0.0)
