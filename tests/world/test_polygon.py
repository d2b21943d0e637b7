"""world.polygon.voronoi_polygons: every robot's cell, tiling Ω, ties to the lower id."""

from __future__ import annotations

import numpy as np
import pytest

from plant.grid import Grid
from world.polygon import polygon_area, polygon_cell, voronoi_polygons
from world.voronoi import assign_all

SENSORS = Grid(30).nodes


def _inside(poly: np.ndarray, pts: np.ndarray, tol: float) -> np.ndarray:
    """Points (P, 2) inside convex CCW ``poly`` by more than ``tol`` from every edge."""
    ok = np.ones(len(pts), dtype=bool)
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        cross = (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0])
        ok &= cross > tol * np.hypot(*(b - a))
    return ok


@pytest.mark.parametrize("n", [1, 2, 5, 16, 60])
def test_cells_tile_the_square_and_hold_the_rules_sensors(n):
    rng = np.random.default_rng(n)
    pts = rng.uniform(0.05, 0.95, size=(n, 2))
    cells = voronoi_polygons(pts)
    assert len(cells) == n
    assert sum(polygon_area(c) for c in cells) == pytest.approx(1.0, abs=1e-9)
    owner = assign_all(SENSORS, pts)
    for i, c in enumerate(cells):
        assert polygon_area(c) > 0
        # every sensor well inside robot i's polygon is robot i's under the discrete rule
        assert (owner[_inside(c, SENSORS, 1e-9)] == i).all()
        # it is polygon_cell against the others nearest first, to the bit (ending the loop
        # at the first robot too far is skipping all the rest) ...
        others = np.delete(pts, i, axis=0)
        nearest_first = others[np.argsort(np.hypot(*(others - pts[i]).T), kind="stable")]
        assert np.array_equal(polygon_cell(pts[i], nearest_first), c)
        # ... and the same polygon in any order
        assert polygon_area(polygon_cell(pts[i], others[::-1])) == pytest.approx(polygon_area(c), abs=1e-12)


def test_robots_at_one_position_leave_the_cell_to_the_lowest_id():
    """The discrete rule gives every tied sensor to the lower id; so do the polygons."""
    pts = np.array([[0.7, 0.7], [0.2, 0.3], [0.7, 0.7], [0.2, 0.3], [0.2, 0.3]])
    cells = voronoi_polygons(pts)
    assert [len(c) for c in cells][2:] == [0, 0, 0] and cells[2].shape == (0, 2)
    assert len(cells[0]) >= 3 and len(cells[1]) >= 3
    assert polygon_area(cells[0]) + polygon_area(cells[1]) == pytest.approx(1.0, abs=1e-12)
    owner = assign_all(SENSORS, pts)
    assert set(np.unique(owner).tolist()) == {0, 1}
    for i in (0, 1):
        assert (owner[_inside(cells[i], SENSORS, 1e-9)] == i).all()


def test_no_robot_no_cell():
    assert voronoi_polygons(np.zeros((0, 2))) == []
