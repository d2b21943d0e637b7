"""Polygonal Voronoi cells clipped to Ω = [0, 1]² (Sutherland–Hodgman clipping).

A cell is the unit square cut by the perpendicular-bisector half-plane of each
neighbour; polygons stay convex throughout.  Coordinates in domain units; polygons are
(V, 2) float arrays, counter-clockwise.  Pure numpy.
"""

from __future__ import annotations

import numpy as np

UNIT_SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def clip_halfplane(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Keep the part of convex ``poly`` (V, 2) where ``normal · x <= offset``.

    Returns ``poly`` itself when it lies wholly inside, an empty (0, 2) array when
    wholly outside.  A line through a vertex may repeat that vertex (a zero-length
    edge, harmless to areas and moments)."""
    if len(poly) == 0:
        return poly
    sides = (poly @ normal - offset).tolist()
    inside = [v <= 0.0 for v in sides]
    if all(inside):
        return poly
    if not any(inside):
        return poly[:0]
    # In Python floats: the same IEEE operations, one at a time, as numpy's on (2,) rows
    # (so the same doubles), without numpy's cost per call on such small arrays.
    pts = poly.tolist()
    out: list[list[float]] = []
    n = len(pts)
    for k in range(n):
        (ax, ay), (bx, by) = pts[k], pts[(k + 1) % n]
        sa, sb = sides[k], sides[(k + 1) % n]
        if sa <= 0.0:
            out.append([ax, ay])
        if (sa <= 0.0) != (sb <= 0.0):
            f = sa / (sa - sb)
            out.append([ax + f * (bx - ax), ay + f * (by - ay)])
    return np.array(out)


def polygon_cell(p: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """(V, 2) Voronoi cell of a robot at ``p`` (2,) given (K, 2) neighbour positions, in Ω.

    Neighbours are taken in the order given.  One farther from ``p`` than twice the
    current cell's reach (plus a margin far above rounding) cannot cut it — its bisector
    half-plane holds every vertex, so clipping would return the polygon unchanged — and
    is skipped: the result is the same array, at a fraction of the cost for many robots.
    A neighbour at ``p`` itself defines no bisector and is skipped too (who owns a
    shared position is the tie rule's business: :func:`voronoi_polygons`).
    """
    p = np.asarray(p, dtype=float)
    q_all = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    return _cut(p, q_all, np.hypot(q_all[:, 0] - p[0], q_all[:, 1] - p[1]).tolist(), nearest_first=False)


def _cut(p: np.ndarray, q_all: np.ndarray, dist: list[float], nearest_first: bool) -> np.ndarray:
    """The unit square cut by the bisectors of ``q_all`` (K, 2) at distances ``dist`` from
    ``p``, as :func:`polygon_cell` says.  ``nearest_first``: ``dist`` ascends, so the first
    neighbour too far to cut ends the loop (the cell's reach only shrinks): the same
    polygon as skipping every later one."""
    poly = UNIT_SQUARE.copy()
    reach = _reach(poly, p)
    for k, q in enumerate(q_all):
        if dist[k] > 2.0 * reach + 1e-9:
            if nearest_first:
                break
            continue
        d = q - p
        dx, dy = d.tolist()
        if dx == 0.0 and dy == 0.0:
            continue  # a co-located neighbour defines no bisector
        cut = clip_halfplane(poly, d, float(d @ (p + q)) / 2.0)
        if cut is not poly:
            poly = cut
            reach = _reach(poly, p)
    return poly


def voronoi_polygons(points: np.ndarray) -> list[np.ndarray]:
    """Every robot's polygonal cell: entry i is the (V, 2) cell of robot i at ``points[i]``
    (``points`` (N, 2), indexed by robot id).

    Each is :func:`polygon_cell` of its robot against the others taken nearest first,
    so the cell shrinks at once and the loop ends at the first robot too far to cut it.
    Robots at one position follow the tie rule of :mod:`world.voronoi` (a tie goes to
    the lower id): the lowest id of the group gets the cell, the others an empty (0, 2)
    array — so the cells tile Ω as the discrete cells tile the mesh.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(p)
    dist = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])  # (N, N)
    order = np.argsort(dist, axis=1, kind="stable")
    cells: list[np.ndarray] = []
    for i in range(n):
        if n > 1 and (dist[i, :i] == 0.0).any():  # a lower id at the same position owns it all
            cells.append(UNIT_SQUARE[:0])
            continue
        others = order[i][order[i] != i]
        cells.append(_cut(p[i], p[others], dist[i, others].tolist(), nearest_first=True))
    return cells


def _reach(poly: np.ndarray, p: np.ndarray) -> float:
    """Largest distance from ``p`` to a vertex of ``poly`` (0 for an empty polygon)."""
    return float(np.hypot(poly[:, 0] - p[0], poly[:, 1] - p[1]).max()) if len(poly) else 0.0


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of ``poly`` (V, 2): > 0 counter-clockwise, 0 below three vertices."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))
