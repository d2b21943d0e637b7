"""world.polygon.voronoi_polygons: every robot's cell, tiling Ω, ties to the lower id."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.grid import Grid
from diffmas.world.polygon import polygon_area, polygon_cell, scene_cells, voronoi_polygons
from diffmas.world.voronoi import assign_all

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


def _layouts() -> list[np.ndarray]:
    """Random, lattice, coincident and collinear robot layouts (N, 2) in Ω."""
    rng = np.random.default_rng(17)
    g = (np.arange(9) + 0.5) / 9
    lattice = np.array([(x, y) for x in g for y in g])
    out = [rng.uniform(0.0, 1.0, size=(n, 2)) for n in (1, 2, 3, 7, 16, 81, 150)]
    out += [lattice, lattice[rng.permutation(81)], (np.column_stack([np.arange(16) // 4, np.arange(16) % 4]) + 0.5) / 4]
    clustered = rng.uniform(0.4, 0.45, size=(30, 2))
    out.append(np.concatenate([clustered, rng.uniform(0.0, 1.0, size=(10, 2))]))
    # coincident: repeated positions, in mixed id order, including all at one point
    dup = rng.uniform(0.1, 0.9, size=(6, 2))
    out += [dup[rng.integers(0, 6, size=20)], np.tile([[0.3, 0.6]], (5, 1)),
            np.concatenate([lattice[:20], lattice[5:15], lattice[:3]])]
    # collinear: on a row, a column, a diagonal; with one off the line; with repeats
    t = np.linspace(0.05, 0.95, 12)
    out += [np.column_stack([t, np.full(12, 0.5)]), np.column_stack([np.full(12, 0.25), t[::-1]]),
            np.column_stack([t, t]), np.vstack([np.column_stack([t, 1 - t]), [[0.8, 0.8]]]),
            np.column_stack([t[[0, 3, 3, 7, 0]], np.full(5, 0.5)])]
    # on Ω's edges and corners
    out.append(np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0], [0.0, 0.5], [1.0, 1.0]]))
    return out


@pytest.mark.parametrize("pts", _layouts(), ids=lambda p: f"n{len(p)}")
def test_scene_cells_are_voronoi_polygons(pts):
    """The batched cells are the cell-by-cell ones: same vertex counts, same vertices to
    1e-12 (the same clipping, a vertex's side only summed in another order); the tie rule
    leaves the same robots empty."""
    ref, fast = voronoi_polygons(pts), scene_cells(pts)
    assert len(fast) == len(ref) == len(pts)
    for a, b in zip(ref, fast):
        assert b.shape == a.shape and b.dtype == np.float64
        assert np.allclose(a, b, rtol=0.0, atol=1e-12)
    assert sum(polygon_area(c) for c in fast) == pytest.approx(1.0, abs=1e-9)


def test_scene_cells_of_no_robot():
    assert scene_cells(np.zeros((0, 2))) == []


# Coordinates on a coarse grid of Ω: coincident, collinear and co-circular robots are common.
_coarse = st.integers(0, 8).map(lambda k: k / 8)
_fine = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.one_of(_coarse, _fine), st.one_of(_coarse, _fine)), min_size=1, max_size=40))
def test_scene_cells_are_voronoi_polygons_for_any_layout(xy):
    pts = np.array(xy, dtype=float)
    for a, b in zip(voronoi_polygons(pts), scene_cells(pts), strict=True):
        assert b.shape == a.shape
        assert np.allclose(a, b, rtol=0.0, atol=1e-12)
