"""Exact point-to-boundary geometry of the obstacle shapes on the wire (circle, polygon).

Shared by the plant (ground-truth collisions and clearances) and the agents (what a
robot does about the obstacles it perceives), as :mod:`diffmas.world.radio_channel` is shared by the
radio and the agents' sample channel: both sides must measure one distance.  Pure numpy,
vectorised over query points.  Lengths are domain lengths.

Every query returns a :class:`Nearest`: for P query points, the distance to the
boundary (0 inside), the closest boundary point, the outward unit normal there and the
radius of curvature of the boundary at that point (the circle's radius; 0 at a polygon
vertex; inf along a polygon edge).  The curvature is what the Ge & Cui force needs to be
the exact gradient of its potential for a shape that is not a point
(:mod:`diffmas.agents.avoidance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

_EPS = 1e-12


@dataclass(frozen=True)
class Nearest:
    """Nearest-boundary facts for P query points."""

    distance: np.ndarray
    """(P,) distance from each point to the boundary, 0 for points inside."""
    closest: np.ndarray
    """(P, 2) the closest point of the boundary."""
    normal: np.ndarray
    """(P, 2) outward unit normal at ``closest`` (for an outside point: from the closest
    point towards the query point)."""
    curvature: np.ndarray
    """(P,) radius of curvature of the boundary at ``closest``: circle R, vertex 0, edge inf."""


def circle_nearest(points: np.ndarray, center: np.ndarray, radius: float) -> Nearest:
    """Nearest facts for points (P, 2) against the circle (center (2,), radius ≥ 0)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    d = p - np.asarray(center, dtype=float)
    norm = np.hypot(d[:, 0], d[:, 1])
    u = np.where(norm[:, None] > _EPS, d / np.maximum(norm, _EPS)[:, None], np.array([1.0, 0.0]))
    return Nearest(distance=np.maximum(norm - radius, 0.0), closest=center + radius * u, normal=u,
                   curvature=np.full(len(p), float(radius)))


def _ring(vertices: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) (V, 2): each edge's start and end."""
    a = np.asarray(vertices, dtype=float).reshape(-1, 2)
    return a, np.concatenate([a[1:], a[:1]])


def polygon_area2(vertices: ArrayLike) -> float:
    """Twice the signed area of a polygon (V, 2): > 0 when counter-clockwise."""
    a, b = _ring(vertices)
    return float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))


def _inside(px: np.ndarray, py: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Crossing-number test; px, py (P, 1) against edges a → b (V, 2)."""
    ay, by = a[:, 1], b[:, 1]
    straddle = (ay > py) != (by > py)
    dy = by - ay
    safe = np.where(np.abs(dy) > _EPS, dy, 1.0)
    x_cross = a[:, 0] + (py - ay) * (b[:, 0] - a[:, 0]) / safe
    return (np.count_nonzero(straddle & (px < x_cross), axis=1) % 2) == 1


def inside_polygon(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(P,) bool: points (P, 2) strictly inside the simple polygon (V, 2) (crossing number)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = _ring(vertices)
    return _inside(p[:, 0:1], p[:, 1:2], a, b)


def polygon_nearest(points: np.ndarray, vertices: np.ndarray) -> Nearest:
    """Nearest facts for points (P, 2) against a simple polygon (V, 2), either orientation."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = _ring(vertices)
    if float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])) < 0.0:
        a, b = _ring(a[::-1])
    ex, ey = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]          # (V,) edges, counter-clockwise
    elen2 = np.maximum(ex * ex + ey * ey, _EPS)
    px, py = p[:, 0:1], p[:, 1:2]                         # (P, 1)
    rx, ry = px - a[:, 0], py - a[:, 1]                    # (P, V)
    s = np.clip((rx * ex + ry * ey) / elen2, 0.0, 1.0)
    gx, gy = rx - s * ex, ry - s * ey                      # query point minus the foot on each edge
    d2 = gx * gx + gy * gy
    k = np.argmin(d2, axis=1)
    rows = np.arange(len(p))
    gap = np.stack([gx[rows, k], gy[rows, k]], axis=1)
    closest = p - gap
    dist = np.sqrt(d2[rows, k])
    inside = _inside(px, py, a, b)
    elen = np.sqrt(elen2[k])
    edge_normal = np.stack([ey[k] / elen, -ex[k] / elen], axis=1)  # outward for CCW
    outside = (~inside) & (dist > _EPS)
    normal = np.where(outside[:, None], gap / np.maximum(dist, _EPS)[:, None], edge_normal)
    sk = s[rows, k]
    curvature = np.where(((sk <= 0.0) | (sk >= 1.0)) & outside, 0.0, np.inf)
    return Nearest(distance=np.where(inside, 0.0, dist), closest=closest, normal=normal, curvature=curvature)


def shape_nearest(points: np.ndarray, kind: str, center: np.ndarray, radius: float,
                  vertices: np.ndarray) -> Nearest:
    """Nearest facts against a wire shape: ``kind`` "circle" (center, radius) or "polygon"
    (world ``vertices`` (V, 2))."""
    return circle_nearest(points, center, radius) if kind == "circle" else polygon_nearest(points, vertices)
