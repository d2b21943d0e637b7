"""The agent's pure decision: cell → centroid → held command and spray (MODEL §3).

Units: positions in domain units, accelerations in units/s², spray in ρ/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .polygon import polygon_cell, weighted_centroid
from .voronoi import discrete_cell

CellModel = Literal["discrete", "polygon"]


@dataclass(frozen=True)
class ControlParams:
    kp: float = 3.0
    kv: float = 1.0
    spray_gain: float = 320.0
    mobile: bool = True
    cell: CellModel = "discrete"
    intervals: int = 30


@dataclass(frozen=True)
class Decision:
    acceleration: tuple[float, float]
    spray: float
    target: tuple[float, float]
    cell_size: int


def decide(
    params: ControlParams,
    sensors: np.ndarray,
    readings: np.ndarray,
    me: int,
    position: np.ndarray,
    velocity: np.ndarray,
    neighbour_ids: np.ndarray,
    neighbour_positions: np.ndarray,
) -> Decision:
    """One control update of robot ``me``.

    sensors (M, 2) and readings (M,) are the mesh; position/velocity (2,) the robot's
    own state; neighbour_ids (K,) / neighbour_positions (K, 2) what it knows of others.
    The acceleration a = kp (c − p) − kv v is held whole (damping included) until
    the next update; the spray is spray_gain · mean(readings in the cell), ≥ 0.
    """
    p = np.asarray(position, dtype=float)
    cell = discrete_cell(sensors, me, p, neighbour_ids, neighbour_positions)
    inside = readings[cell]
    size = int(cell.sum())
    spray = params.spray_gain * max(float(inside.mean()), 0.0) if size else 0.0
    if params.cell == "polygon":
        poly = polygon_cell(p, neighbour_positions)
        target = weighted_centroid(poly, readings, params.intervals, fallback=p)
    else:
        w = np.maximum(inside, 0.0)
        wsum = float(w.sum())
        target = (w @ sensors[cell]) / wsum if wsum > 0.0 else p
    if params.mobile:
        acc = params.kp * (target - p) - params.kv * np.asarray(velocity, dtype=float)
    else:
        acc = np.zeros(2)
    return Decision(
        acceleration=(float(acc[0]), float(acc[1])),
        spray=spray,
        target=(float(target[0]), float(target[1])),
        cell_size=size,
    )
