"""Whole-tick arrays for the plant's accounting of the robots' commands (pure).

``diag/comm`` ages every neighbour each robot knows (and judges its cell, with
:func:`diffmas.plant.truth.unpack_cells` / :func:`diffmas.plant.truth.cell_errors`); done robot by robot
this was a few small numpy calls per robot per tick.  :func:`known_ages` does it for the
whole tick at once; the plant then sums and writes rows per robot in the same order, so
every figure is what the per-robot code gave.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import chain

import numpy as np


def known_ages(seqs: Sequence[Sequence[int]], times: np.ndarray, tick: int, t: float) -> np.ndarray:
    """Age (s) at time ``t`` of every known neighbour, robots' lists concatenated.

    ``seqs``: per robot, the sequence numbers (= tick of sending) of what it knows;
    ``times`` (tick + 1,): simulated time of each tick so far.  A sequence number outside
    [0, tick] (a robot cannot know the future) counts as age 0."""
    flat = np.fromiter(chain.from_iterable(seqs), dtype=np.int64, count=sum(map(len, seqs)))
    flat = np.where((flat >= 0) & (flat <= tick), flat, tick)
    return np.maximum(t - times[flat], 0.0)
