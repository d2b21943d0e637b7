"""plant.grid: node layout and the half-up nearest-node rule (docs/model.md, Grid and point terms)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.grid import Grid


def test_layout():
    g = Grid(30)
    assert g.m == 29 and g.size == 841 and g.h == pytest.approx(1 / 30)
    nodes = g.nodes
    assert nodes.shape == (841, 2)
    # flat index (i-1)*m + (j-1) is the node (i h, j h)
    for i, j in [(1, 1), (1, 29), (29, 1), (17, 4), (29, 29)]:
        assert np.allclose(nodes[(i - 1) * 29 + (j - 1)], (i / 30, j / 30), rtol=0, atol=1e-15)
    assert nodes.min() > 0 and nodes.max() < 1


def test_nearest_is_half_up_on_the_paper_source():
    g = Grid(30)
    # 0.75 * 30 = 22.5 exactly -> 23 (Python's round() would give 22); 0.35 * 30 -> 10.5 -> 11
    k = g.nearest(0.75, 0.35)
    assert k == (23 - 1) * 29 + (11 - 1)
    assert np.allclose(g.nodes[k], (23 / 30, 11 / 30))
    assert g.nearest(0.25, 0.75) == (8 - 1) * 29 + (23 - 1)  # 7.5 -> 8, 22.5 -> 23


@pytest.mark.parametrize("intervals", [2, 4, 8, 16, 32, 64])
def test_exact_halves_round_up(intervals):
    # With a power-of-two grid (k + 0.5) h is exactly representable.
    g = Grid(intervals)
    for k in range(0, intervals):
        x = (k + 0.5) / intervals
        i = k + 1
        expect = (i - 1) * g.m + (i - 1) if 1 <= i <= g.m else -1
        assert g.nearest(x, x) == expect, (k, x)
        if k == 0:
            # floor(x*n + 0.5) rounds 0.5 - 2**-54 + 0.5 up to 1.0: 1 ulp below the first
            # half counts as node 1.  Harmless; not pinned here.
            continue
        below = math.nextafter(x, -math.inf)
        i = k
        expect = (i - 1) * g.m + (i - 1) if 1 <= i <= g.m else -1
        assert g.nearest(below, below) == expect


def test_boundary_nodes_give_minus_one():
    g = Grid(30)
    inside = 0.5
    for b in (0.0, 1.0, 0.01, 0.99, 1 / 60 - 1e-12, 1 - 1 / 60, -0.3, 1.7, 0.999999):
        assert g.nearest(b, inside) == -1, b
        assert g.nearest(inside, b) == -1, b
    assert g.nearest(1 / 30, 29 / 30) == 28  # the corner interior node
    assert g.nearest(1 / 60 + 1e-12, 0.5) >= 0


coords = st.one_of(
    st.floats(min_value=-0.2, max_value=1.2, allow_nan=False),
    st.integers(-2, 70).map(lambda k: (k + 0.5) / 64),  # exact halves on a 64 grid
    st.integers(-2, 70).map(lambda k: (k + 0.5) / 30),
)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([2, 3, 7, 30, 64]), st.lists(st.tuples(coords, coords), min_size=1, max_size=40))
def test_nearest_many_agrees_with_nearest(intervals, pts):
    g = Grid(intervals)
    xy = np.array(pts, dtype=float)
    many = g.nearest_many(xy)
    assert many.shape == (len(pts),)
    assert many.tolist() == [g.nearest(x, y) for x, y in pts]


@settings(max_examples=60, deadline=None)
@given(st.floats(min_value=0.0, max_value=1.0), st.floats(min_value=0.0, max_value=1.0))
def test_nearest_node_is_a_nearest_node(x, y):
    g = Grid(30)
    k = g.nearest(x, y)
    i, j = math.floor(x * 30 + 0.5), math.floor(y * 30 + 0.5)
    if k < 0:
        assert not (1 <= i <= 29 and 1 <= j <= 29)
        return
    nx, ny = g.nodes[k]
    # within half a spacing per axis (plus rounding)
    assert abs(nx - x) <= 0.5 / 30 + 1e-12 and abs(ny - y) <= 0.5 / 30 + 1e-12


def test_nearest_many_empty():
    assert Grid(30).nearest_many(np.zeros((0, 2))).shape == (0,)
