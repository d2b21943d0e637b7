"""Ground truth the plant can judge the robots' beliefs by (pure).

The true discrete Voronoi diagram of the live robots over the sensor mesh (nearest
robot, ties within ``TIE_TOL`` to the lower id — the rule the robots use), and the error
of a robot's believed cell: the area of the symmetric difference with its true cell,
measured on the mesh (differing sensors × h²).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from agents.voronoi import TIE_TOL, assign_all, screen_slack

_DIRECT = 16_000
"""Up to this many robot–sensor pairs the rule alone costs less than screening first
(it takes fewer numpy calls; measured by bench/bench_cores.py: N = 16 on 29×29 sensors)."""


def _owner_by_rule(sensors: np.ndarray, p: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(M,) the rule itself: of robots ``ids`` (N,) at ``p`` (N, 2), the first (lowest)
    within TIE_TOL of the nearest to each of ``sensors`` (M, 2) — the robots' global diagram."""
    return ids[assign_all(sensors, p)]


def true_owner(sensors: np.ndarray, positions: np.ndarray, live: tuple[int, ...] | list[int]) -> np.ndarray:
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


def unpack_cell(bits: bytes, m: int) -> np.ndarray | None:
    """The (m,) mask an agent packed with ``numpy.packbits`` (None if it is not one)."""
    if len(bits) != (m + 7) // 8:
        return None
    # unpackbits gives 0/1 bytes: viewed as bool, no copy.
    return np.unpackbits(np.frombuffer(bits, dtype=np.uint8), count=m).view(bool)


def cell_error(believed: np.ndarray, owner: np.ndarray, agent: int, cell_area: float) -> float:
    """Area of (believed cell) Δ (true cell of ``agent``), on the mesh."""
    return float(np.count_nonzero(believed ^ (owner == agent))) * cell_area


def unpack_cells(cells: Sequence[bytes], m: int) -> tuple[np.ndarray, np.ndarray]:
    """Every agent's packed cell at once: ((V, m) bool masks of the V valid ones, (len(cells),)
    bool: which were valid) — :func:`unpack_cell` for a tick's commands in three numpy calls."""
    size = (m + 7) // 8
    valid = np.array([len(c) == size for c in cells], dtype=bool)
    packed = np.frombuffer(b"".join(c for c, ok in zip(cells, valid.tolist()) if ok), dtype=np.uint8)
    return np.unpackbits(packed.reshape(-1, size), axis=1, count=m).view(bool), valid


def cell_errors(believed: np.ndarray, owner: np.ndarray, agents: np.ndarray, cell_area: float) -> np.ndarray:
    """(V,) :func:`cell_error` of believed cells (V, m) of ``agents`` (V,) against ``owner`` (m,)."""
    truth = owner[None, :] == np.asarray(agents, dtype=np.int64)[:, None]
    return np.count_nonzero(believed ^ truth, axis=1) * cell_area


__all__ = ["TIE_TOL", "true_owner", "unpack_cell", "unpack_cells", "cell_error", "cell_errors"]
