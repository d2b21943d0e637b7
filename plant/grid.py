"""The square grid of the plant and the point-term convention.

Ω = [0, 1]² with ``intervals`` intervals per side, h = 1/intervals.  The state lives
on the m × m interior nodes (i h, j h), i, j = 1..m, m = intervals − 1; flat index
``(i − 1) * m + (j − 1)`` (C order of an (m, m) array indexed [i−1, j−1]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Grid:
    intervals: int

    @property
    def h(self) -> float:
        return 1.0 / self.intervals

    @property
    def m(self) -> int:
        """Interior nodes per side."""
        return self.intervals - 1

    @property
    def size(self) -> int:
        return self.m * self.m

    @cached_property
    def nodes(self) -> np.ndarray:
        """(m², 2) coordinates of the interior nodes (= the sensors), flat order."""
        r = np.arange(1, self.intervals) * self.h
        x, y = np.meshgrid(r, r, indexing="ij")
        return np.column_stack([x.ravel(), y.ravel()])

    def nearest(self, x: float, y: float) -> int:
        """Flat index of the interior node nearest (x, y), or −1 on a boundary node.

        Halves round *up*: ``floor(x / h + 0.5)`` (0.75 with h = 1/30 is 22.5 → 23).
        """
        i = math.floor(x * self.intervals + 0.5)
        j = math.floor(y * self.intervals + 0.5)
        if not (1 <= i <= self.m and 1 <= j <= self.m):
            return -1
        return (i - 1) * self.m + (j - 1)

    def nearest_many(self, xy: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`nearest` for an (N, 2) array; −1 where on the boundary."""
        ij = np.floor(np.asarray(xy, dtype=float) * self.intervals + 0.5).astype(np.int64)
        ok = np.all((ij >= 1) & (ij <= self.m), axis=1)
        flat = (ij[:, 0] - 1) * self.m + (ij[:, 1] - 1)
        return np.where(ok, flat, -1)
