"""Spatial cells of the keyed beacon transport (pure).

The domain Ω = [0, 1]² is cut into square cells of side ``size`` (domain lengths);
cell (cx, cy) covers [cx·size, (cx+1)·size) × [cy·size, (cy+1)·size), the last row and
column closed at 1.  A robot publishes its beacon under the key of the cell it is in
(:meth:`diffmas.bus.keys.Keys.beacon`) and subscribes to every cell that meets the disc it can
hear from, so the beacons Zenoh delivers to it grow with its neighbourhood, not with
the swarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Cell = tuple[int, int]

SLACK = 1e-9
"""Domain lengths added to a disc's radius so that rounding never leaves a cell out."""


@dataclass(frozen=True)
class CellGrid:
    """Square cells of side ``size`` (domain lengths, 0 < size ≤ 1) over Ω = [0, 1]²."""

    size: float

    def __post_init__(self) -> None:
        if not 0.0 < self.size <= 1.0:
            raise ValueError(f"cell size {self.size!r} must be in (0, 1]")

    @property
    def count(self) -> int:
        """Cells per side."""
        return math.ceil(1.0 / self.size - 1e-12)

    def _index(self, coord: float) -> int:
        return min(self.count - 1, max(0, math.floor(coord / self.size)))

    def cell_of(self, x: float, y: float) -> Cell:
        """The cell holding point (x, y); points outside Ω go to the nearest border cell."""
        return self._index(x), self._index(y)

    def cells_within(self, x: float, y: float, radius: float) -> frozenset[Cell]:
        """Every cell that meets the closed disc of ``radius`` around (x, y).

        With a hair of slack (:data:`SLACK`): :meth:`cell_of` divides, the distances
        here multiply, and the two may round a point on a cell edge differently.
        """
        s, n = self.size, self.count
        reach = radius + SLACK
        lo_x, hi_x = self._index(x - reach), self._index(x + reach)
        lo_y, hi_y = self._index(y - reach), self._index(y + reach)
        r2 = reach * reach
        out = []
        for cx in range(lo_x, hi_x + 1):
            # Distance from the centre to the cell's x-interval (0 when inside it); the
            # border cells reach beyond Ω, as cell_of sends outside points to them.
            x0 = cx * s if cx > 0 else -math.inf
            x1 = (cx + 1) * s if cx < n - 1 else math.inf
            dx = max(x0 - x, 0.0, x - x1)
            for cy in range(lo_y, hi_y + 1):
                y0 = cy * s if cy > 0 else -math.inf
                y1 = (cy + 1) * s if cy < n - 1 else math.inf
                dy = max(y0 - y, 0.0, y - y1)
                if dx * dx + dy * dy <= r2:
                    out.append((cx, cy))
        return frozenset(out)
