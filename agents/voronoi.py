"""Discrete Voronoi cells over the sensor mesh (MODEL §3, step 1).

The cell of robot ``me`` is the set of sensors nearer to it than to any robot it
knows of; ties go to the lower robot id.  Squared distances within ``TIE_TOL`` of
the nearest count as ties, so the rule means what it says on symmetric layouts
(in floating point 0.5 − 1/3 ≠ 2/3 − 0.5).  Pure numpy.
"""

from __future__ import annotations

import numpy as np

TIE_TOL = 1e-12
"""Squared distances (domain units²) this close count as equal."""


def _sqdist_many(sensors: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, M) squared distances from K points to M sensors."""
    dx = sensors[None, :, 0] - points[:, 0:1]
    dy = sensors[None, :, 1] - points[:, 1:2]
    return dx * dx + dy * dy


def _cell_against(sensors: np.ndarray, d_me: np.ndarray, me: int, ids: np.ndarray, pos: np.ndarray) -> np.ndarray:
    if len(ids) == 0:
        return np.ones(len(sensors), dtype=bool)
    d = _sqdist_many(sensors, pos)
    best = np.minimum(d_me, d.min(axis=0)) + TIE_TOL
    mask = d_me <= best
    lower = ids < me
    if lower.any():
        # A lower id within the tie band of the nearest takes the sensor.
        mask &= d[lower].min(axis=0) > best
    return mask


def certificate_radius(rho: float) -> float:
    """The radius that certifies a cell reaching ``rho`` from its robot (MODEL §4).

    A robot q can take a sensor s of the cell only if |s − q|² ≤ |s − p|² + TIE_TOL,
    hence only if |q − p| ≤ rho + sqrt(rho² + TIE_TOL): the cell computed from the
    neighbours within R is exact once R is at least that (2·rho, plus the tie band).
    """
    return rho + float(np.sqrt(rho * rho + TIE_TOL))


def certifiable_reach(radius: float) -> float:
    """The inverse: the distance from the robot within which a cell is certain, knowing
    every robot within ``radius`` (≈ radius / 2)."""
    return max(0.0, (radius * radius - TIE_TOL) / (2.0 * radius)) if radius > 0.0 else 0.0


def cell_certificate(sensors: np.ndarray, my_pos: np.ndarray, mask: np.ndarray) -> float:
    """The smallest radius certifying the discrete cell ``mask`` of a robot at ``my_pos``.

    0 for an empty cell (more neighbours can only remove sensors from it).
    """
    if not mask.any():
        return 0.0
    d = sensors[mask] - np.asarray(my_pos, dtype=float)
    return certificate_radius(float(np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]).max())))


def discrete_cell(
    sensors: np.ndarray, me: int, my_pos: np.ndarray, ids: np.ndarray, positions: np.ndarray
) -> np.ndarray:
    """Boolean (M,) mask of the sensors in robot ``me``'s cell.

    sensors: (M, 2) sensor coordinates; my_pos: (2,); ids: (K,) ids of the known
    neighbours (not ``me``); positions: (K, 2) their positions.

    Only neighbours that can matter are compared: with ρ the largest distance from
    me to a sensor of the cell found so far, a robot farther than
    :func:`certificate_radius` (ρ) ≈ 2ρ cannot take any of its sensors, so the cell is
    exact (the certification of MODEL §4).
    """
    ids = np.asarray(ids, dtype=np.int64)
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    p = np.asarray(my_pos, dtype=float)
    d_me = _sqdist_many(sensors, p[None, :])[0]
    if len(ids) == 0:
        return np.ones(len(sensors), dtype=bool)
    dist = np.hypot(positions[:, 0] - p[0], positions[:, 1] - p[1])
    order = np.argsort(dist, kind="stable")
    k = min(len(ids), 8)
    while True:
        sel = order[:k]
        mask = _cell_against(sensors, d_me, me, ids[sel], positions[sel])
        reach = certificate_radius(float(np.sqrt(d_me[mask].max()))) if mask.any() else 0.0
        # Everyone within the certificate radius (plus a rounding margin) must be included.
        need = int(np.searchsorted(dist[order], reach + 1e-9, side="right"))
        if need <= k:
            return mask
        k = need


def assign_all(sensors: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(M,) index of the owning robot of every sensor (global diagram, same tie rule)."""
    d = _sqdist_many(sensors, np.asarray(positions, dtype=float).reshape(-1, 2))
    best = d.min(axis=0) + TIE_TOL
    return np.argmax(d <= best, axis=0)
