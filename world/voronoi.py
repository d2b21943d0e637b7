"""Discrete Voronoi cells over the sensor mesh (docs/model.md, Actuators, step 1).

The cell of robot ``me`` is the set of sensors nearer to it than to any robot it
knows of; ties go to the lower robot id.  Squared distances within ``TIE_TOL`` of
the nearest count as ties, so the rule means what it says on symmetric layouts
(in floating point 0.5 − 1/3 ≠ 2/3 − 0.5).  Pure numpy.

Cost.  The rule compares squared distances (sx − qx)² + (sy − qy)², computed so, for
every sensor and robot.  :func:`cell_indices` first *screens* the sensors with one
matrix product — d_me − d_q is linear in the sensor — which settles, with a margin
far above rounding, that a sensor is surely in the cell or surely out; only the few
it cannot settle (those within ~1e-10 of a bisector, and any non-finite value) are
decided by the rule itself.  The cell is the same bit for bit as comparing every
sensor, for a fraction of the numpy calls (which, at these sizes, is the cost).

The whole diagram: :func:`assign_all` (the rule, robots by index) and
:func:`nearest_owner` (robots by id, screened the same way) — what the plant judges the
robots' cells by and the recorder's views draw.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

TIE_TOL = 1e-12
"""Squared distances (domain units²) this close count as equal."""

FIRST_NEIGHBOURS = 8
"""How many of the nearest neighbours the first attempt at a cell compares against."""

_MARGIN = 1e-11
"""The screen's slack relative to the squared coordinates' scale (their rounding is ~1e-15)."""


def screen_slack(scale: float) -> float:
    """How far a screened squared-distance difference must clear zero to settle a sensor
    without the tie rule: TIE_TOL plus a margin far above the rounding of coordinates of
    magnitude ``scale`` (non-finite for non-finite coordinates: then nothing is settled)."""
    return TIE_TOL + _MARGIN * (1.0 + 4.0 * scale * scale)


def _sqdist_many(sensors: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, M) squared distances from K points (K, 2) to M sensors (M, 2)."""
    dx = sensors[None, :, 0] - points[:, 0:1]
    dy = sensors[None, :, 1] - points[:, 1:2]
    return dx * dx + dy * dy


def _squared_from(sensors: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(M,) squared distances from ``p`` (2,) to ``sensors`` (M, 2), as :func:`_sqdist_many`."""
    d = sensors - p
    d *= d
    return d[:, 0] + d[:, 1]


def _rule(sensors: np.ndarray, p: np.ndarray, me: int, ids: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(C,) bool: the rule itself — those of ``sensors`` (C, 2) that robot ``me`` at ``p``
    (2,) keeps against the robots ``ids`` (K,) at ``pos`` (K, 2), K ≥ 1."""
    d = _sqdist_many(sensors, np.concatenate([p[None, :], pos]))  # row 0: me
    d_me = d[0]
    best = np.minimum.reduce(d, axis=0)
    best += TIE_TOL
    mask = d_me <= best
    lower = ids < me
    if lower.any():
        # A lower id within the tie band of the nearest takes the sensor.
        mask &= np.minimum.reduce(d[1:][lower], axis=0) > best
    return mask


@dataclass(frozen=True)
class Mesh:
    """A sensor mesh and what the screen derives from it alone, derived once (a robot's
    sensors are the same every tick: :func:`cell_indices` takes one of these to skip it)."""

    sensors: np.ndarray
    """(M, 2) sensor coordinates."""
    homogeneous: np.ndarray
    """(3, M): the sensors' coordinates over a row of ones."""
    scale: float
    """The largest |coordinate| of a sensor (0 with no sensor)."""

    @staticmethod
    def of(sensors: np.ndarray) -> Mesh:
        s = np.asarray(sensors, dtype=float)
        if s.shape[1:] != (2,) or s.ndim != 2:
            s = s.reshape(-1, 2)
        homogeneous = np.empty((3, len(s)))
        homogeneous[:2] = s.T
        homogeneous[2] = 1.0
        return Mesh(s, homogeneous, float(np.maximum.reduce(np.abs(s), axis=None)) if len(s) else 0.0)


def _screen(mesh: Mesh, p: np.ndarray, w: np.ndarray, w_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(sure (M,) bool, unsure (U,) ascending indices) of the mesh's sensors (M, 2) against
    the robots at p + ``w`` (K, 2), K ≥ 1, ``w_max`` ≥ their largest |w|.

    With u = s − p, d_me − d_q = 2 w·u − |w|² = (2w, −|w|² − 2 w·p) · (s, 1): one (K, 3)
    @ (3, M) product gives it for every robot and sensor.  Its largest value over the
    robots, compared with a slack of TIE_TOL + 1e-11 × the coordinates' squared scale,
    says *surely in* (every robot farther by more than the tie band: the rule keeps the
    sensor whatever the ids) or *surely out* (some robot nearer by more than the tie
    band: the rule drops it).  What is within the slack, or not finite, is unsure.
    """
    m = len(mesh.sensors)
    px, py = p.tolist()
    ax, ay = px + px, py + py
    scale = mesh.scale + max(abs(px), abs(py)) + w_max
    slack = screen_slack(scale)
    # (K, 3): a handful of rows, cheaper in floats than in numpy calls.
    plane = np.array([(wx + wx, wy + wy, -(wx * (wx + ax) + wy * (wy + ay))) for wx, wy in w.tolist()])
    gap = np.maximum.reduce(plane @ mesh.homogeneous, axis=0)
    sure = gap < -slack
    if not math.isfinite(slack):  # a non-finite input: leave it all to the rule
        return sure, np.arange(m)
    return sure, (np.abs(gap) <= slack).nonzero()[0]


def certificate_radius(rho: float) -> float:
    """The radius that certifies a cell reaching ``rho`` from its robot (docs/model.md, Neighbours).

    A robot q can take a sensor s of the cell only if |s − q|² ≤ |s − p|² + TIE_TOL,
    hence only if |q − p| ≤ rho + sqrt(rho² + TIE_TOL): the cell computed from the
    neighbours within R is exact once R is at least that (2·rho, plus the tie band).
    """
    return rho + math.sqrt(rho * rho + TIE_TOL)


def certifiable_reach(radius: float) -> float:
    """The inverse: the distance from the robot within which a cell is certain, knowing
    every robot within ``radius`` (≈ radius / 2)."""
    return max(0.0, (radius * radius - TIE_TOL) / (2.0 * radius)) if radius > 0.0 else 0.0


def _certificate_of(d_cell: np.ndarray) -> float:
    """:func:`certificate_radius` of a cell whose sensors are at squared distances ``d_cell``."""
    # math.sqrt and numpy's sqrt are both correctly rounded: the same double.
    return certificate_radius(math.sqrt(np.maximum.reduce(d_cell))) if len(d_cell) else 0.0


def cell_certificate(sensors: np.ndarray, my_pos: np.ndarray, mask: np.ndarray) -> float:
    """The smallest radius certifying the discrete cell ``mask`` of a robot at ``my_pos``.

    0 for an empty cell (more neighbours can only remove sensors from it).
    """
    return _certificate_of(_squared_from(sensors[mask], np.asarray(my_pos, dtype=float)))


def cell_indices(
    sensors: np.ndarray | Mesh, me: int, my_pos: np.ndarray, ids: np.ndarray, positions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """(the (M,) bool mask of robot ``me``'s cell, its ascending indices, its certificate radius).

    sensors: (M, 2) sensor coordinates, or their :class:`Mesh`; my_pos: (2,); ids: (K,) ids of the known
    neighbours (not ``me``); positions: (K, 2) their positions.  The radius is
    :func:`cell_certificate` of the cell (length; 0 for an empty cell).

    Only neighbours that can matter are compared: with ρ the largest distance from
    me to a sensor of the cell found so far, a robot farther than
    :func:`certificate_radius` (ρ) ≈ 2ρ cannot take any of its sensors, so the cell is
    exact (the certification of docs/model.md, Neighbours).
    """
    mesh: Mesh | None = None
    if isinstance(sensors, Mesh):
        mesh, sensors = sensors, sensors.sensors
    ids = np.asarray(ids, dtype=np.int64)
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    p = np.asarray(my_pos, dtype=float)
    if len(ids) == 0:
        return np.ones(len(sensors), dtype=bool), np.arange(len(sensors)), _certificate_of(_squared_from(sensors, p))
    w = positions - p
    dist = np.hypot(w[:, 0], w[:, 1])
    order = dist.argsort(kind="stable")
    sorted_dist = dist[order]
    k = min(len(ids), FIRST_NEIGHBOURS)
    first = order[:k]
    cell, unsure = _screen(mesh if mesh is not None else Mesh.of(sensors), p, w[first], float(sorted_dist[k - 1]))
    if len(unsure):
        cell[unsure] = _rule(sensors[unsure], p, me, ids[first], positions[first])
    idx = cell.nonzero()[0]
    reach = _certificate_of(_squared_from(sensors[idx], p))
    # Everyone within the certificate radius (plus a rounding margin) must be included.
    need = int(sorted_dist.searchsorted(reach + 1e-9, side="right"))
    if need <= k:
        return cell, idx, reach
    # Rarely, farther robots matter.  More robots only remove sensors from what the
    # k nearest leave (those not surely out), so the rule runs on those alone.
    cell[unsure] = True
    cand = cell.nonzero()[0]
    near = sensors[cand]
    d_me = _squared_from(near, p)
    while True:
        sel = order[:need]
        inside = _rule(near, p, me, ids[sel], positions[sel])
        reach = _certificate_of(d_me[inside])
        k, need = need, int(sorted_dist.searchsorted(reach + 1e-9, side="right"))
        if need <= k:
            cell[:] = False
            cell[cand[inside]] = True
            return cell, cand[inside], reach


def discrete_cell(
    sensors: np.ndarray, me: int, my_pos: np.ndarray, ids: np.ndarray, positions: np.ndarray
) -> np.ndarray:
    """Boolean (M,) mask of the sensors in robot ``me``'s cell (see :func:`cell_indices`)."""
    return cell_indices(sensors, me, my_pos, ids, positions)[0]


def assign_all(sensors: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(M,) index of the owning robot of every sensor (global diagram, same tie rule)."""
    d = _sqdist_many(sensors, np.asarray(positions, dtype=float).reshape(-1, 2))
    best = d.min(axis=0) + TIE_TOL
    return np.argmax(d <= best, axis=0)


_DIRECT = 16_000
"""Up to this many robot–sensor pairs the rule alone costs less than screening first
(it takes fewer numpy calls; measured by bench/bench_cores.py: N = 16 on 29×29 sensors)."""


def _owner_by_rule(sensors: np.ndarray, p: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(M,) the rule itself: of robots ``ids`` (N,) at ``p`` (N, 2), the first (lowest)
    within TIE_TOL of the nearest to each of ``sensors`` (M, 2) — the robots' global diagram."""
    return ids[assign_all(sensors, p)]


def nearest_owner(sensors: np.ndarray, positions: np.ndarray, live: Sequence[int]) -> np.ndarray:
    """(M,) id of the live robot owning each sensor (−1 if no robot is live).

    sensors (M, 2), positions (N_all, 2) indexed by robot id.  The nearest robot has the
    largest  G = 2 q·s − |q|² = |s|² − |s − q|²,  one (N, 3) @ (3, M) product for all;
    where the runner-up is behind by more than a slack far above rounding (TIE_TOL +
    1e-11 × the coordinates' squared scale) the nearest is the owner whatever the ids.
    Only the rest (ties, near-ties, non-finite values) go through the rule on squared
    distances, so the result is the rule's exactly.
    """
    ids = np.array(sorted(live), dtype=np.int64)
    m = len(sensors)
    if len(ids) == 0:
        return np.full(m, -1, dtype=np.int64)
    p = np.asarray(positions, dtype=float)[ids]
    if len(ids) == 1 or m == 0:
        return np.full(m, ids[0], dtype=np.int64)
    if len(ids) * m <= _DIRECT:
        return _owner_by_rule(sensors, p, ids)
    scale = float(np.abs(sensors).max()) + float(np.abs(p).max())
    slack = screen_slack(scale)
    if not math.isfinite(slack):  # a non-finite input: the rule decides all
        return _owner_by_rule(sensors, p, ids)
    plane = np.empty((len(ids), 3))
    np.multiply(p, 2.0, out=plane[:, :2])
    plane[:, 2] = -(p[:, 0] * p[:, 0] + p[:, 1] * p[:, 1])
    homogeneous = np.empty((3, m))
    homogeneous[:2] = sensors.T
    homogeneous[2] = 1.0
    g = plane @ homogeneous
    top = g.argmax(axis=0)
    cols = np.arange(m)
    lead = g[top, cols]
    g[top, cols] = -np.inf
    unsure = ((lead - g.max(axis=0)) <= slack).nonzero()[0]
    owner = ids[top]
    if len(unsure):
        owner[unsure] = _owner_by_rule(sensors[unsure], p, ids)
    return owner
