"""Ground truth the plant can judge the robots' beliefs by (pure).

The true discrete Voronoi diagram of the live robots over the sensor mesh (nearest
robot, ties within ``TIE_TOL`` to the lower id — the rule the robots use), and the error
of a robot's believed cell: the area of the symmetric difference with its true cell,
measured on the mesh (differing sensors × h²).
"""

from __future__ import annotations

import numpy as np

TIE_TOL = 1e-12
"""Squared distances this close count as equal (as in agents.voronoi)."""


def true_owner(sensors: np.ndarray, positions: np.ndarray, live: tuple[int, ...] | list[int]) -> np.ndarray:
    """(M,) id of the live robot owning each sensor (−1 if no robot is live)."""
    ids = np.array(sorted(live), dtype=np.int64)
    if len(ids) == 0:
        return np.full(len(sensors), -1, dtype=np.int64)
    p = np.asarray(positions, dtype=float)[ids]
    dx = sensors[None, :, 0] - p[:, 0:1]
    dy = sensors[None, :, 1] - p[:, 1:2]
    d = dx * dx + dy * dy
    best = d.min(axis=0) + TIE_TOL
    return ids[np.argmax(d <= best, axis=0)]


def unpack_cell(bits: bytes, m: int) -> np.ndarray | None:
    """The (m,) mask an agent packed with ``numpy.packbits`` (None if it is not one)."""
    if len(bits) != (m + 7) // 8:
        return None
    return np.unpackbits(np.frombuffer(bits, dtype=np.uint8), count=m).astype(bool)


def cell_error(believed: np.ndarray, owner: np.ndarray, agent: int, cell_area: float) -> float:
    """Area of (believed cell) Δ (true cell of ``agent``), on the mesh."""
    return float(np.count_nonzero(believed ^ (owner == agent))) * cell_area
