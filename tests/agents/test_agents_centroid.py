"""world.polygon (clipped Voronoi polygons) and agents.centroid (exact density moments)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from diffmas.agents.centroid import density_moments, node_values, weighted_centroid
from diffmas.plant.grid import Grid
from diffmas.world.polygon import UNIT_SQUARE, clip_halfplane, polygon_area, polygon_cell

N = 30
H = 1.0 / N
SENSORS = Grid(N).nodes


def inside(poly, q, tol=1e-12):
    """q inside-or-on convex CCW poly."""
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) < -tol:
            return False
    return True


def exact_moments(poly):
    """(A, ∫x, ∫y, ∫x², ∫xy, ∫y²) of a simple CCW polygon (Green's theorem)."""
    x, y = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    c = x * y1 - x1 * y
    A = c.sum() / 2
    Sx = ((x + x1) * c).sum() / 6
    Sy = ((y + y1) * c).sum() / 6
    Sxx = ((x * x + x * x1 + x1 * x1) * c).sum() / 12
    Syy = ((y * y + y * y1 + y1 * y1) * c).sum() / 12
    Sxy = ((x * y1 + 2 * x * y + 2 * x1 * y1 + x1 * y) * c).sum() / 24
    return A, Sx, Sy, Sxx, Sxy, Syy


# --- clipping ---------------------------------------------------------------------
def test_clip_halfplane_cases():
    sq = UNIT_SQUARE.copy()
    left = clip_halfplane(sq, np.array([1.0, 0.0]), 0.5)  # x <= 0.5
    assert polygon_area(left) == pytest.approx(0.5)
    assert (left[:, 0] <= 0.5 + 1e-15).all()
    assert {tuple(v) for v in np.round(left, 12)} == {(0.0, 0.0), (0.5, 0.0), (0.5, 1.0), (0.0, 1.0)}
    assert clip_halfplane(sq, np.array([1.0, 0.0]), 2.0) is sq  # wholly inside: unchanged
    assert len(clip_halfplane(sq, np.array([1.0, 0.0]), -0.1)) == 0  # wholly outside: empty
    assert len(clip_halfplane(sq[:0], np.array([1.0, 0.0]), 0.5)) == 0
    diag = clip_halfplane(sq, np.array([1.0, 1.0]), 1.0)  # x + y <= 1: a triangle
    # (a line through a vertex may repeat that vertex; harmless zero-length edges)
    assert len({tuple(v) for v in diag}) == 3 and polygon_area(diag) == pytest.approx(0.5)
    corner = clip_halfplane(sq, np.array([-1.0, -1.0]), -1.75)  # x + y >= 1.75
    assert polygon_area(corner) == pytest.approx(0.5 * 0.25 * 0.25)
    # a vertex exactly on the line counts as inside
    touch = clip_halfplane(sq, np.array([1.0, 1.0]), 0.0)
    assert all(inside(sq, v) for v in touch) and polygon_area(touch) == 0.0


@settings(max_examples=60, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5))
def test_clip_halfplane_complementary_pieces_add_up(angle, offset):
    n = np.array([np.cos(angle), np.sin(angle)])
    a = clip_halfplane(UNIT_SQUARE, n, offset)
    b = clip_halfplane(UNIT_SQUARE, -n, -offset)
    assert polygon_area(a) >= -1e-15 and polygon_area(b) >= -1e-15  # stays CCW
    assert polygon_area(a) + polygon_area(b) == pytest.approx(1.0, abs=1e-12)
    if len(a):
        assert (a @ n <= offset + 1e-12).all()


def test_polygon_area():
    assert polygon_area(UNIT_SQUARE) == 1.0
    assert polygon_area(UNIT_SQUARE[::-1]) == -1.0  # CW is negative
    assert polygon_area(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])) == 0.5
    assert polygon_area(np.zeros((2, 2))) == 0.0


# --- cells ------------------------------------------------------------------------
generators = st.lists(st.tuples(st.floats(0.001, 0.999), st.floats(0.001, 0.999)), min_size=1, max_size=9)


@settings(max_examples=60, deadline=None)
@given(generators)
def test_polygon_cells_tile_the_square(pts):
    P = np.array(pts)
    dists = np.hypot(*(P[:, None, :] - P[None, :, :]).transpose(2, 0, 1))
    assume(len(P) == 1 or dists[~np.eye(len(P), dtype=bool)].min() > 1e-3)
    cells = [polygon_cell(P[i], np.delete(P, i, axis=0)) for i in range(len(P))]
    areas = [polygon_area(c) for c in cells]
    assert all(a > 0 for a in areas)
    assert sum(areas) == pytest.approx(1.0, abs=1e-9)
    for i, c in enumerate(cells):
        assert inside(c, P[i])
        assert (c >= -1e-12).all() and (c <= 1 + 1e-12).all()
        # every vertex is at least as close to its generator as to any other
        d = np.hypot(*(c[:, None, :] - P[None, :, :]).transpose(2, 0, 1))
        assert (d[:, i] <= d.min(axis=1) + 1e-9).all()
    # random points lie in the cell of their nearest generator
    rng = np.random.default_rng(len(P))
    for q in rng.random((20, 2)):
        nearest = int(np.argmin(np.hypot(*(P - q).T)))
        assert inside(cells[nearest], q, tol=1e-9)


def test_cell_without_neighbours_is_the_square_and_colocated_is_ignored():
    p = np.array([0.3, 0.6])
    assert polygon_area(polygon_cell(p, np.zeros((0, 2)))) == 1.0
    assert polygon_area(polygon_cell(p, p[None])) == 1.0
    half = polygon_cell(np.array([0.25, 0.5]), np.array([[0.75, 0.5], [0.25, 0.5]]))
    assert polygon_area(half) == pytest.approx(0.5)


# --- density moments --------------------------------------------------------------
def linear_readings(a, b, c):
    return a + b * SENSORS[:, 0] + c * SENSORS[:, 1]


inner = st.floats(H, 1 - H)


@st.composite
def inner_rectangles(draw):
    x0, x1 = sorted((draw(inner), draw(inner)))
    y0, y1 = sorted((draw(inner), draw(inner)))
    assume(x1 - x0 > 1e-3 and y1 - y0 > 1e-3)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


@st.composite
def inner_triangles(draw):
    t = np.array([[draw(inner), draw(inner)] for _ in range(3)])
    area = polygon_area(t)
    assume(abs(area) > 1e-4)
    return t if area > 0 else t[::-1].copy()


def _check_linear(poly, a, b, c):
    A, Sx, Sy, Sxx, Sxy, Syy = exact_moments(poly)
    m0, mx, my = density_moments(poly, linear_readings(a, b, c), N)
    assert m0 == pytest.approx(a * A + b * Sx + c * Sy, rel=1e-10, abs=1e-13)
    assert mx == pytest.approx(a * Sx + b * Sxx + c * Sxy, rel=1e-10, abs=1e-13)
    assert my == pytest.approx(a * Sy + b * Sxy + c * Syy, rel=1e-10, abs=1e-13)


coef = st.floats(-0.45, 0.45)


@settings(max_examples=30, deadline=None)
@given(st.one_of(inner_rectangles(), inner_triangles()), coef, coef)
def test_moments_exact_for_linear_density_away_from_the_boundary(poly, b, c):
    _check_linear(poly, 1.0, b, c)  # 1 + b x + c y > 0 on Ω: no clipping


def test_moments_exact_on_grid_aligned_rectangle_and_specific_triangle():
    rect = np.array([[3 * H, 2 * H], [7 * H, 2 * H], [7 * H, 5 * H], [3 * H, 5 * H]])  # whole cells only
    _check_linear(rect, 2.0, 0.7, -0.4)
    tri = np.array([[0.2, 0.2], [0.8, 0.3], [0.4, 0.9]])
    _check_linear(tri, 1.0, 0.3, 0.3)


@settings(max_examples=25, deadline=None)
@given(st.one_of(inner_rectangles(), inner_triangles(), st.just(UNIT_SQUARE.copy())), st.floats(0.01, 50.0))
def test_moments_exact_for_constant_density(poly, value):
    A, Sx, Sy, *_ = exact_moments(poly)
    m0, mx, my = density_moments(poly, np.full(SENSORS.shape[0], value), N)
    assert (m0, mx, my) == pytest.approx((value * A, value * Sx, value * Sy), rel=1e-10)


def test_whole_square_mass_is_the_trapezoid_rule_of_padded_nodes():
    rng = np.random.default_rng(5)
    r = rng.random(SENSORS.shape[0])
    F = node_values(r, N)
    assert F.shape == (N + 1, N + 1)
    assert np.array_equal(F[1:-1, 1:-1], r.reshape(N - 1, N - 1))
    assert np.array_equal(F[0, 1:-1], F[1, 1:-1]) and F[0, 0] == F[1, 1]
    w = np.ones(N + 1)
    w[0] = w[-1] = 0.5
    trap = H * H * float(w @ F @ w)
    m0, _, _ = density_moments(UNIT_SQUARE, r, N)
    assert m0 == pytest.approx(trap, rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(0.05, 0.95), st.integers(0, 2**32 - 1))
def test_moments_are_additive_over_a_cut(angle, frac, seed):
    """Cutting a polygon in two exercises the cut-cell quadrature; the halves must add up."""
    r = np.random.default_rng(seed).random(SENSORS.shape[0])
    n = np.array([np.cos(angle), np.sin(angle)])
    off = float(n @ np.array([frac, 1 - frac]))
    a = clip_halfplane(UNIT_SQUARE, n, off)
    b = clip_halfplane(UNIT_SQUARE, -n, -off)
    whole = np.array(density_moments(UNIT_SQUARE, r, N))
    parts = np.array(density_moments(a, r, N)) + np.array(density_moments(b, r, N))
    assert np.allclose(parts, whole, rtol=1e-11, atol=1e-13)


def test_negative_readings_count_as_zero_and_degenerate_polygons_have_no_mass():
    r = -np.ones(SENSORS.shape[0])
    assert density_moments(UNIT_SQUARE, r, N) == (0.0, 0.0, 0.0)
    assert density_moments(UNIT_SQUARE[:2], np.ones(SENSORS.shape[0]), N) == (0.0, 0.0, 0.0)


def test_weighted_centroid():
    fallback = np.array([0.1, 0.2])
    zero = np.zeros(SENSORS.shape[0])
    assert np.array_equal(weighted_centroid(UNIT_SQUARE, zero, N, fallback), fallback)
    assert np.array_equal(weighted_centroid(UNIT_SQUARE[:0], np.ones(SENSORS.shape[0]), N, fallback), fallback)
    ones = np.ones(SENSORS.shape[0])
    assert np.allclose(weighted_centroid(UNIT_SQUARE, ones, N, fallback), [0.5, 0.5], atol=1e-12)
    tri = np.array([[0.2, 0.2], [0.8, 0.3], [0.4, 0.9]])
    assert np.allclose(weighted_centroid(tri, ones, N, fallback), tri.mean(axis=0), atol=1e-12)
    # a density concentrated on one sensor pulls the centroid to it
    spike = zero.copy()
    k = Grid(N).nearest(0.7, 0.4)
    spike[k] = 1.0
    c = weighted_centroid(UNIT_SQUARE, spike, N, fallback)
    assert np.allclose(c, SENSORS[k], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=2, max_size=40), st.data())
def test_skipping_far_neighbours_leaves_the_cell_bit_identical(points, data):
    """polygon_cell skips robots too far to cut the cell: the same array as clipping by all."""
    pts = np.array(points)
    i = data.draw(st.integers(0, len(pts) - 1))
    p, others = pts[i], np.delete(pts, i, axis=0)
    poly = UNIT_SQUARE.copy()
    for q in others:
        if (q - p).any():
            poly = clip_halfplane(poly, q - p, float((q - p) @ (p + q)) / 2.0)
    cell = polygon_cell(p, others)
    assert cell.shape == poly.shape and (cell == poly).all()
