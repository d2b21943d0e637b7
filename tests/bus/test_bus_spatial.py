"""bus.spatial: the cells of the keyed beacon transport."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from diffmas.bus.spatial import SLACK, CellGrid

unit = st.floats(0.0, 1.0)
sizes = st.sampled_from([0.05, 0.1, 0.125, 0.3, 0.5, 1.0])


def _gap(grid: CellGrid, cell: tuple[int, int], x: float, y: float) -> float:
    """Distance from (x, y) to the cell's square (border cells as squares: Ω only)."""
    s = grid.size
    x0, x1 = cell[0] * s, min(1.0, (cell[0] + 1) * s)
    y0, y1 = cell[1] * s, min(1.0, (cell[1] + 1) * s)
    return math.hypot(max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1))


@given(sizes, unit, unit)
@example(0.1, 0.30000000000000004, 0.5)
@example(0.05, 0.15, 0.35)
def test_cell_of_holds_the_point(size, x, y):
    g = CellGrid(size)
    cx, cy = g.cell_of(x, y)
    assert 0 <= cx < g.count and 0 <= cy < g.count
    assert _gap(g, (cx, cy), x, y) <= 1e-15  # 0 but for rounding on a cell edge


@settings(max_examples=80, deadline=None)
@given(sizes, unit, unit, st.floats(0.0, 0.8), st.lists(st.tuples(unit, unit), min_size=1, max_size=30))
def test_cells_within_covers_the_disc_and_nothing_beyond(size, x, y, radius, points):
    g = CellGrid(size)
    cells = g.cells_within(x, y, radius)
    # Every point of Ω in the disc lies in a listed cell ...
    for px, py in points:
        if math.hypot(px - x, py - y) <= radius:
            assert g.cell_of(px, py) in cells
    # ... and every listed cell meets the disc (inside Ω, the centre being in Ω).
    for cell in cells:
        assert _gap(g, cell, x, y) <= radius + 2 * SLACK
    # Exactly the cells that meet it (with the slack).
    every = {(i, j) for i in range(g.count) for j in range(g.count)}
    assert {c for c in every if _gap(g, c, x, y) <= radius} <= cells
    assert cells <= {c for c in every if _gap(g, c, x, y) <= radius + 2 * SLACK}


def test_counts_and_bad_sizes():
    assert CellGrid(0.125).count == 8 and CellGrid(0.3).count == 4 and CellGrid(1.0).count == 1
    assert CellGrid(0.125).cells_within(0.51, 0.52, 0.0) == {(4, 4)}
    assert CellGrid(0.125).cells_within(0.5, 0.51, 0.0) == {(3, 4), (4, 4)}  # on an edge: both
    assert len(CellGrid(0.1).cells_within(0.5, 0.5, 2.0)) == 100
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="cell size"):
            CellGrid(bad)
