"""Density-weighted centroids of polygonal cells (the cells: :mod:`diffmas.world.polygon`).

The density is the bilinear interpolant of the sensor readings (boundary nodes take
their interior neighbour's value, as the Neumann ghost does), integrated exactly over
the polygon: whole grid cells by 2×2 Gauss–Legendre, cut cells by clipping and a
degree-3 triangle rule.  Coordinates in domain units; polygons are (V, 2) arrays, CCW.
"""

from __future__ import annotations

import numpy as np

from diffmas.world.polygon import clip_halfplane


def node_values(readings: np.ndarray, intervals: int) -> np.ndarray:
    """(n+1, n+1) nodal density including boundary nodes (edge-padded interior)."""
    m = intervals - 1
    return np.pad(np.maximum(readings.reshape(m, m), 0.0), 1, mode="edge")


_G = 0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)
# Degree-3 triangle rule (Strang–Fix): barycentric points and weights.
_TRI_B = np.array([[1 / 3, 1 / 3, 1 / 3], [0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6]])
_TRI_W = np.array([-27 / 48, 25 / 48, 25 / 48, 25 / 48])


def _bilinear(F: np.ndarray, h: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    n = F.shape[0] - 1
    i = np.clip(np.floor(x / h).astype(int), 0, n - 1)
    j = np.clip(np.floor(y / h).astype(int), 0, n - 1)
    u, v = x / h - i, y / h - j
    return (F[i, j] * (1 - u) * (1 - v) + F[i + 1, j] * u * (1 - v)
            + F[i, j + 1] * (1 - u) * v + F[i + 1, j + 1] * u * v)


def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (P, 2) inside-or-on convex CCW ``poly``."""
    ok = np.ones(len(pts), dtype=bool)
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        cross = (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0])
        ok &= cross >= -1e-15
    return ok


def density_moments(poly: np.ndarray, readings: np.ndarray, intervals: int) -> tuple[float, float, float]:
    """(∫ρ, ∫xρ, ∫yρ) over ``poly`` of the bilinear density from the readings."""
    if len(poly) < 3:
        return 0.0, 0.0, 0.0
    h = 1.0 / intervals
    F = node_values(readings, intervals)
    lo = np.clip(np.floor(poly.min(axis=0) / h).astype(int), 0, intervals - 1)
    hi = np.clip(np.ceil(poly.max(axis=0) / h).astype(int), 1, intervals)
    gi, gj = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]), indexing="ij")
    ci, cj = gi.ravel(), gj.ravel()
    corners = [(0, 0), (1, 0), (1, 1), (0, 1)]
    full = np.ones(len(ci), dtype=bool)
    for di, dj in corners:
        full &= _inside(poly, np.column_stack([(ci + di) * h, (cj + dj) * h]))
    m0 = mx = my = 0.0
    # Whole cells: 2×2 Gauss is exact for the bilinear density times x or y.
    fi, fj = ci[full], cj[full]
    for gx in _G:
        for gy in _G:
            x, y = (fi + gx) * h, (fj + gy) * h
            f = _bilinear(F, h, x, y) * (h * h / 4.0)
            m0 += float(f.sum())
            mx += float(f @ x)
            my += float(f @ y)
    for i, j in zip(ci[~full].tolist(), cj[~full].tolist()):
        piece = poly
        x0, y0 = i * h, j * h
        for normal, off in (((-1.0, 0.0), -x0), ((1.0, 0.0), x0 + h), ((0.0, -1.0), -y0), ((0.0, 1.0), y0 + h)):
            piece = clip_halfplane(piece, np.array(normal), off)
            if len(piece) < 3:
                break
        if len(piece) < 3:
            continue
        a = piece[0]
        for k in range(1, len(piece) - 1):
            b, c = piece[k], piece[k + 1]
            area = 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
            if area == 0.0:
                continue
            pts = _TRI_B @ np.array([a, b, c])
            f = _bilinear(F, h, pts[:, 0], pts[:, 1]) * _TRI_W * area
            m0 += float(f.sum())
            mx += float(f @ pts[:, 0])
            my += float(f @ pts[:, 1])
    return m0, mx, my


def weighted_centroid(poly: np.ndarray, readings: np.ndarray, intervals: int, fallback: np.ndarray) -> np.ndarray:
    """Density-weighted centroid of ``poly``; ``fallback`` when it holds no mass."""
    m0, mx, my = density_moments(poly, readings, intervals)
    if m0 <= 0.0:
        return np.asarray(fallback, dtype=float)
    return np.array([mx / m0, my / m0])
