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
    Robots at one position follow the tie rule of :mod:`diffmas.world.voronoi` (a tie goes to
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


def scene_cells(points: np.ndarray) -> list[np.ndarray]:
    """:func:`voronoi_polygons` for all robots at once: the same cells (entry i the (V, 2)
    cell of robot i, an empty (0, 2) array for a robot at a lower id's position), each
    cut by the same bisectors in the same order (nearest first, ending at the first one
    too far to cut), with the vertices of the same clipping — only evaluated as batched
    numpy over every cell still being cut, instead of one small array per cell and
    bisector.  The side of each vertex is summed in another order, so a vertex may differ
    from :func:`voronoi_polygons`'s in its last bits.  For drawing (the recorder's scene);
    the agents' own cells are :func:`polygon_cell`'s.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(p)
    if n == 0:
        return []
    dist = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])  # (N, N)
    order = np.argsort(dist, axis=1, kind="stable")
    nbr = order[order != np.arange(n)[:, None]].reshape(n, n - 1)  # (N, N-1) others, nearest first
    nd = np.take_along_axis(dist, nbr, axis=1)
    owned = ~np.tril(dist == 0.0, k=-1).any(axis=1)  # no lower id at the same position
    verts = np.broadcast_to(UNIT_SQUARE, (n, 4, 2)).copy()  # (N, W, 2), rows padded past count
    count = np.full(n, 4)
    reach = _reaches(verts, count, p)
    active = owned.copy()
    for k in range(n - 1):
        rows = np.flatnonzero(active)
        far = nd[rows, k] > 2.0 * reach[rows] + 1e-9
        active[rows[far]] = False  # the cell's reach only shrinks: no later robot cuts it
        rows = rows[~far]
        q, c = p[nbr[rows, k]], p[rows]
        d = q - c
        cuts = (d[:, 0] != 0.0) | (d[:, 1] != 0.0)  # a co-located neighbour defines no bisector
        rows, q, c, d = rows[cuts], q[cuts], c[cuts], d[cuts]
        if len(rows) == 0:
            if not active.any():
                break
            continue
        offset = (d[:, 0] * (c[:, 0] + q[:, 0]) + d[:, 1] * (c[:, 1] + q[:, 1])) / 2.0
        new, new_count = _clip_rows(verts[rows], count[rows], d, offset)
        if new.shape[1] > verts.shape[1]:
            verts = np.concatenate([verts, np.zeros((n, new.shape[1] - verts.shape[1], 2))], axis=1)
        verts[rows, : new.shape[1]] = new
        count[rows] = new_count
        reach[rows] = _reaches(new, new_count, c)
    return [verts[i, : count[i]].copy() if owned[i] else UNIT_SQUARE[:0] for i in range(n)]


def _clip_rows(verts: np.ndarray, count: np.ndarray, normal: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`clip_halfplane` of M convex polygons at once: row r of ``verts`` (M, W, 2)
    holds ``count[r]`` vertices, cut to ``normal[r] · x <= offset[r]`` (``normal`` (M, 2),
    ``offset`` (M,)).  Returns the cut polygons (M, W', 2), padded past their new counts
    (M,): each vertex inside, followed by the crossing of the edge it starts when that
    edge crosses the line — :func:`clip_halfplane`'s vertices in its order."""
    m, w, _ = verts.shape
    slot = np.arange(w)
    valid = slot < count[:, None]
    # as a stacked matmul: the same doubles as clip_halfplane's ``poly @ normal``
    sides = np.matmul(verts, normal[:, :, None])[..., 0] - offset[:, None]  # (M, W)
    rows = np.arange(m)[:, None]
    nxt = (slot + 1) % np.maximum(count, 1)[:, None]
    s_after = sides[rows, nxt]
    inside = sides <= 0.0
    emit = np.empty((m, w, 2), dtype=bool)  # vertex k, then edge k's crossing
    np.logical_and(valid, inside, out=emit[..., 0])
    np.logical_and(valid, inside != (s_after <= 0.0), out=emit[..., 1])
    r, j, c = np.nonzero(emit)
    new_count = np.bincount(r, minlength=m)
    at = np.cumsum(emit.reshape(m, 2 * w), axis=1)[r, 2 * j + c] - 1
    pts = verts[r, j]
    x = c == 1
    a, b = pts[x], verts[r[x], nxt[r[x], j[x]]]
    sa, sb = sides[r[x], j[x]], s_after[r[x], j[x]]
    f = (sa / (sa - sb))[:, None]
    pts[x] = a + f * (b - a)
    out = np.zeros((m, max(int(new_count.max()), 1), 2))
    out[r, at] = pts
    return out, new_count


def _reaches(verts: np.ndarray, count: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`_reach` of each padded polygon row of ``verts`` (M, W, 2) from ``p`` (M, 2)."""
    r = np.hypot(verts[..., 0] - p[:, 0, None], verts[..., 1] - p[:, 1, None])
    r[np.arange(verts.shape[1])[None, :] >= count[:, None]] = 0.0
    return r.max(axis=1)


def _reach(poly: np.ndarray, p: np.ndarray) -> float:
    """Largest distance from ``p`` to a vertex of ``poly`` (0 for an empty polygon)."""
    return float(np.hypot(poly[:, 0] - p[0], poly[:, 1] - p[1]).max()) if len(poly) else 0.0


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of ``poly`` (V, 2): > 0 counter-clockwise, 0 below three vertices."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))
