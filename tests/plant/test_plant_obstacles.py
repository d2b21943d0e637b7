"""Obstacle shapes (exact distances), motion, and the ground-truth safety monitor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.obstacles import Motion, Obstacle, SafetyMonitor, chamfered_rectangle, circle, perceived, polygon, rectangle
from diffmas.world.shapes import circle_nearest, inside_polygon, polygon_nearest

coord = st.floats(-2.0, 2.0, allow_nan=False)
SETTINGS = settings(max_examples=150, deadline=None)


def _rect_distance(px: float, py: float, w: float, h: float) -> float:
    """Distance to an axis-aligned w × h rectangle centred at 0 (0 inside), by formula."""
    return math.hypot(max(abs(px) - w / 2, 0.0), max(abs(py) - h / 2, 0.0))


@SETTINGS
@given(coord, coord, st.floats(0.01, 1.0), st.floats(0.01, 1.0))
def test_rectangle_distance_is_exact(x, y, w, h):
    o = Obstacle(0, rectangle(w, h), Motion(path=np.zeros((1, 2))))
    near = o.nearest(0.0, np.array([[x, y]]))
    assert near.distance[0] == pytest.approx(_rect_distance(x, y, w, h), abs=1e-12)
    if near.distance[0] > 1e-9:  # the closest point is that far away, and on the boundary
        assert math.hypot(x - near.closest[0, 0], y - near.closest[0, 1]) == pytest.approx(near.distance[0])
        assert _rect_distance(*near.closest[0], w, h) == pytest.approx(0.0, abs=1e-12)
        assert np.hypot(*near.normal[0]) == pytest.approx(1.0)


@SETTINGS
@given(coord, coord, st.floats(0.01, 1.0), st.floats(0.01, 1.0), st.floats(-180.0, 180.0), coord, coord)
def test_rotated_rectangle_distance_is_exact(x, y, w, h, angle, cx, cy):
    o = Obstacle(0, rectangle(w, h), Motion(path=np.array([[cx, cy]])), angle=angle)
    a = math.radians(angle)
    # the point in the body frame: rotate back by the heading
    bx = math.cos(a) * (x - cx) + math.sin(a) * (y - cy)
    by = -math.sin(a) * (x - cx) + math.cos(a) * (y - cy)
    assert o.nearest(0.0, np.array([[x, y]])).distance[0] == pytest.approx(_rect_distance(bx, by, w, h), abs=1e-9)


@SETTINGS
@given(coord, coord, st.floats(0.0, 1.0), coord, coord)
def test_circle_distance_is_exact(x, y, r, cx, cy):
    near = circle_nearest(np.array([[x, y]]), np.array([cx, cy]), r)
    assert near.distance[0] == pytest.approx(max(math.hypot(x - cx, y - cy) - r, 0.0), abs=1e-12)
    assert math.hypot(near.closest[0, 0] - cx, near.closest[0, 1] - cy) == pytest.approx(r)
    assert near.curvature[0] == r


def _chamfer_distance(px: float, py: float, w: float, h: float, c: float) -> float:
    """Independent formula: a chamfered rectangle is the rectangle cut by |x|/a + |y|/b ≤ 1
    style corner planes; by symmetry fold into the first quadrant and take the distance
    to the 3 boundary pieces there (top edge, corner cut, right edge)."""
    x, y = abs(px), abs(py)
    W, H = w / 2, h / 2

    def seg(ax, ay, bx, by):
        ex, ey = bx - ax, by - ay
        s = min(max(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        return math.hypot(x - ax - s * ex, y - ay - s * ey)

    inside = x <= W and y <= H and (x - (W - c)) + (y - (H - c)) <= c
    if inside:
        return 0.0
    return min(seg(0, H, W - c, H), seg(W - c, H, W, H - c), seg(W, H - c, W, 0))


@SETTINGS
@given(coord, coord, st.floats(0.05, 1.0), st.floats(0.05, 1.0), st.floats(0.01, 0.99))
def test_chamfered_rectangle_distance_is_exact(x, y, w, h, frac):
    c = frac * min(w, h) / 2
    o = Obstacle(0, chamfered_rectangle(w, h, c), Motion(path=np.zeros((1, 2))))
    assert o.nearest(0.0, np.array([[x, y]])).distance[0] == pytest.approx(_chamfer_distance(x, y, w, h, c), abs=1e-9)


def test_polygon_distance_against_a_dense_boundary_sample_either_orientation():
    rng = np.random.default_rng(3)
    tri = np.array([[0.0, 0.0], [1.0, 0.2], [0.3, 0.9], [0.1, 0.5]])  # a simple, non-convex quad
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    boundary = np.vstack([a + t * (b - a) for a, b in zip(tri, np.roll(tri, -1, axis=0))])
    pts = rng.uniform(-0.5, 1.5, (300, 2))
    for verts in (tri, tri[::-1]):
        near = polygon_nearest(pts, verts)
        sample = np.sqrt(((pts[:, None, :] - boundary[None]) ** 2).sum(-1)).min(axis=1)
        inside = inside_polygon(pts, verts)
        assert np.all(near.distance[inside] == 0.0)
        assert np.allclose(near.distance[~inside], sample[~inside], atol=3e-4)
        assert np.all(near.distance[~inside] <= sample[~inside] + 1e-12)  # exact is never above a sample


def test_polygon_normal_and_curvature_edge_versus_vertex():
    sq = polygon(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)).vertices
    near = polygon_nearest(np.array([[2.0, 0.5], [2.0, 2.0], [0.5, 0.6]]), sq)
    assert np.allclose(near.normal[0], [1.0, 0.0]) and near.curvature[0] == np.inf   # edge
    assert np.allclose(near.normal[1], [math.sqrt(0.5)] * 2) and near.curvature[1] == 0.0  # vertex
    assert near.distance[2] == 0.0 and np.allclose(near.normal[2], [0.0, 1.0])  # inside: nearest edge


def test_motion_static_constant_velocity_waypoints_and_loop():
    static = Motion(path=np.array([[0.3, 0.4]]))
    assert np.allclose(static.state(7.0)[0], [0.3, 0.4]) and not static.moves
    cv = Motion(path=np.array([[0.0, 0.0]]), velocity=(0.5, -0.25), start=1.0)
    p, v = cv.state(0.5)
    assert np.allclose(p, 0.0) and np.allclose(v, 0.0)  # waits before its start
    p, v = cv.state(3.0)
    assert np.allclose(p, [1.0, -0.5]) and np.allclose(v, [0.5, -0.25])
    wp = Motion(path=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), speed=0.5)
    assert np.allclose(wp.state(1.0)[0], [0.5, 0.0]) and np.allclose(wp.state(1.0)[1], [0.5, 0.0])
    assert np.allclose(wp.state(3.0)[0], [1.0, 0.5]) and np.allclose(wp.state(3.0)[1], [0.0, 0.5])
    p, v = wp.state(10.0)
    assert np.allclose(p, [1.0, 1.0]) and np.allclose(v, 0.0)  # stops at the last waypoint
    loop = Motion(path=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), speed=1.0, loop=True)
    perimeter = 2.0 + math.sqrt(2.0)
    for t in (0.3, 1.7, 2.9):
        assert np.allclose(loop.state(t)[0], loop.state(t + 3 * perimeter)[0])
    assert np.allclose(loop.state(2.0 + math.sqrt(0.5))[0], [0.5, 0.5])  # on the closing leg


def test_monitor_counts_contacts_once_and_measures_clearance():
    obs = (Obstacle(0, circle(0.1), Motion(path=np.array([[0.5, 0.5]]))),)
    mon = SafetyMonitor(obs, body_radius=0.02, forbidden=np.array([0.05]), n_robots=2)
    far = np.array([[0.9, 0.5], [0.1, 0.5]])
    mon.observe(0.0, far, 0.01)
    assert mon.stats.collisions == 0 and mon.stats.min_clearance == pytest.approx(0.4 - 0.1 - 0.02)
    touching = np.array([[0.61, 0.5], [0.1, 0.5]])
    for _ in range(3):  # one contact lasting three steps is one collision
        mon.observe(0.0, touching, 0.01)
    assert mon.stats.collisions == 1 and mon.stats.contact_time == pytest.approx(0.03)
    assert mon.stats.forbidden_time == pytest.approx(0.03)
    mon.observe(0.0, far, 0.01)
    mon.observe(0.0, touching, 0.01)
    st_ = mon.take()
    assert st_.collisions == 2 and st_.min_clearance == pytest.approx(-0.01)
    assert st_.min_robot_distance == pytest.approx(0.51)
    mon.observe(0.0, np.array([[0.2, 0.2], [0.23, 0.2]]), 0.01)
    assert mon.stats.robot_collisions == 1 and mon.total.collisions == 2


def test_monitor_pruning_keeps_the_exact_minimum():
    rng = np.random.default_rng(5)
    obs = (Obstacle(0, rectangle(0.2, 0.05), Motion(path=np.array([[-0.2, 0.5]]), velocity=(0.4, 0.0)), angle=20),
           Obstacle(1, chamfered_rectangle(0.1, 0.06, 0.01), Motion(path=np.array([[0.7, 0.3]]))))
    mon = SafetyMonitor(obs, 0.015, np.array([np.nan, 0.04]), 12)
    p = rng.uniform(0, 1, (12, 2))
    exact = math.inf
    for k in range(300):
        t = k * 0.01
        p = np.clip(p + rng.normal(0, 0.01, p.shape), 0, 1)
        mon.observe(t, p, 0.01)
        exact = min(exact, min(float(o.nearest(t, p).distance.min()) for o in obs) - 0.015)
    assert mon.take().min_clearance == pytest.approx(exact, abs=1e-12)


def test_perception_is_cut_at_the_sensing_range():
    obs = (Obstacle(0, circle(0.05), Motion(path=np.array([[0.5, 0.5]]))),)
    seen = perceived(obs, 0.0, np.array([[0.5, 0.7], [0.5, 0.9]]), 0.2)
    assert seen.tolist() == [[True], [False]]
