"""Ground truth the plant can judge the robots' beliefs by (pure).

The true discrete Voronoi diagram of the live robots over the sensor mesh is
:func:`diffmas.world.voronoi.nearest_owner` (the tie rule the robots use); here: the error of a
robot's believed cell, the area of the symmetric difference with its true cell,
measured on the mesh (differing sensors × h²).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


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

