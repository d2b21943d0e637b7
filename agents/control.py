"""The built-in control law: cell → centroid → held command and spray (docs/model.md, Actuators).

:class:`CvtController` is the law behind the controller interface of
:mod:`diffmas.agents.controller`: the controller every robot runs unless its scenario names
another, and the law's one entry point.  The agent node calls it through
:func:`diffmas.agents.controller.act`, which checks its action and adds the plant-side
layers (a static swarm held still; with avoidance on, the repulsion of
:func:`diffmas.agents.avoidance.compose`, clipped to a_max).

Units: positions in domain units, accelerations in units/s², spray in ρ/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from diffmas.agents.avoidance import AvoidParams, safe_target
from diffmas.agents.beacon_link import KeyedParams
from diffmas.agents.centroid import weighted_centroid
from diffmas.agents.controller import Action, Info, Observation
from diffmas.agents.neighbours import SeekParams, disk_polygon, seek, within
from diffmas.world.polygon import clip_halfplane, polygon_cell
from diffmas.world.radio_channel import ChannelConfig
from diffmas.world.voronoi import Mesh, cell_indices, certificate_radius

CellModel = Literal["discrete", "polygon"]


@dataclass(frozen=True)
class CommParams:
    """How the robot hears (the agent node's settings; ``seek`` is also :class:`CvtController`'s)."""

    seek: SeekParams | None = None
    """Range-limited mode: the incremental neighbour search; None: broadcast."""
    expiry: float | None = None
    """Seconds after which an unheard neighbour is forgotten (None: never)."""
    samples: ChannelConfig | None = None
    """The sensor → agent channel (None: ideal)."""
    period: float = 0.2
    """Control period, s (turns sample latency into ticks)."""
    keyed: KeyedParams | None = None
    """The keyed beacon transport over Zenoh (None: the plant's medium hands beacons over)."""


@dataclass(frozen=True)
class ControlParams:
    kp: float = 3.0
    kv: float = 1.0
    spray_gain: float = 320.0
    mobile: bool = True
    cell: CellModel = "discrete"
    intervals: int = 30
    comm: CommParams = CommParams()
    avoid: AvoidParams | None = None
    """Obstacle avoidance (None or disabled: the paper's law, untouched)."""


class CvtController:
    """The built-in CVT law as a controller (:mod:`diffmas.agents.controller`): what the agent
    node runs, through :func:`diffmas.agents.controller.act`, unless the scenario names another.

    Built from the scenario's ``[agents]`` settings (``params``: kp, kv, spray_gain,
    mobile, cell, the neighbour search, avoidance), not from ``controller_params``.
    What the cells need of the sensor mesh is derived once and kept while
    ``obs.sensors`` is the same array (the node's, never changed in place)."""

    def __init__(self, params: ControlParams, info: Info | None = None) -> None:
        self.params, self.info = params, info
        self.seek = params.comm.seek
        self.avoid = params.avoid if params.avoid is not None and params.avoid.enabled else None
        """The avoidance settings when it is on (None: off)."""
        self._mesh: Mesh | None = None
        """What the cell's screen derives from the sensors, kept while they are the same array."""

    def decide(self, obs: Observation) -> Action:
        """One control update of robot ``obs.id``, before the avoidance layer (which
        :func:`diffmas.agents.controller.act` adds).

        The cell is built from the known neighbours (``obs.neighbour_ids`` /
        ``obs.neighbour_positions``).  Broadcast (no neighbour search): from every one, and
        the reported radius is the one that certifies it.  Otherwise the incremental
        neighbour search of :func:`diffmas.agents.neighbours.seek` chooses the neighbours; an
        uncertified cell is cut to what the robot can certify.  The acceleration
        a = kp (c − p) − kv v is held whole (damping included) until the next update; the
        spray is spray_gain · mean(readings in the cell), ≥ 0.

        With avoidance on, ``obs.obstacles`` are those the robot perceives: the target is
        moved out of forbidden zones (:func:`diffmas.agents.avoidance.safe_target`) and the
        acceleration is a (2,) array for the layer to add F_rep to."""
        params, sensors, readings, me = self.params, obs.sensors, obs.readings, obs.id
        neighbour_ids, neighbour_positions = obs.neighbour_ids, obs.neighbour_positions
        mesh = self._mesh
        if mesh is None or mesh.sensors is not sensors:
            mesh = self._mesh = Mesh.of(sensors)
        p = np.asarray(obs.position, dtype=float)
        poly = None
        if self.seek is None:
            cell, idx, radius = cell_indices(mesh, me, p, neighbour_ids, neighbour_positions)
            certified = True
        else:
            cell, poly, radius, certified = _sought_cell(params, sensors, me, p, neighbour_ids, neighbour_positions,
                                                         self.seek)
            idx = np.flatnonzero(cell)
        # Indexing by the (ascending) indices picks the same values in the same order as the
        # mask would, so sums and products are the same to the bit, at a fraction of the cost.
        inside = readings[idx]
        size = len(idx)
        spray = params.spray_gain * max(float(np.add.reduce(inside)) / size, 0.0) if size else 0.0
        target: np.ndarray | list[float]
        if params.cell == "polygon":
            poly = polygon_cell(p, neighbour_positions) if poly is None else poly
            target = weighted_centroid(poly, readings, params.intervals, fallback=p)
        else:
            w = np.maximum(inside, 0.0)
            wsum = float(np.add.reduce(w))
            # The division in floats: the same IEEE quotient as numpy's.
            target = [c / wsum for c in (w @ sensors[idx]).tolist()] if wsum > 0.0 else p
        tx, ty = float(target[0]), float(target[1])
        av = self.avoid
        acc: tuple[float, float] | np.ndarray
        if not params.mobile:
            acc = (0.0, 0.0)
        elif av is None:
            # Plain floats: the same IEEE operations as numpy on (2,) arrays, without its overhead.
            (px, py), (vx, vy) = p.tolist(), np.asarray(obs.velocity, dtype=float).tolist()
            acc = (params.kp * (tx - px) - params.kv * vx, params.kp * (ty - py) - params.kv * vy)
        else:
            target = safe_target(np.asarray(target, dtype=float), obs.obstacles, av, fallback=p)
            tx, ty = float(target[0]), float(target[1])
            acc = params.kp * (target - p) - params.kv * np.asarray(obs.velocity, dtype=float)
        return Action(acc, spray, (tx, ty), cell, size, float(radius), bool(certified))


def _sought_cell(params: ControlParams, sensors: np.ndarray, me: int, p: np.ndarray, ids: np.ndarray,
                 pos: np.ndarray, sp: SeekParams) -> tuple[np.ndarray, np.ndarray | None, float, bool]:
    """The cell by incremental neighbour search: (mask, polygon or None, radius, certified)."""
    ids = np.asarray(ids, dtype=np.int64)
    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    dist = np.hypot(pos[:, 0] - p[0], pos[:, 1] - p[1])
    last: dict[str, np.ndarray] = {}  # "mask" and "poly" of the cell certified last

    def certificate(sel: np.ndarray) -> float:
        last["mask"], _, need = cell_indices(sensors, me, p, ids[sel], pos[sel])
        if params.cell == "polygon":
            poly = polygon_cell(p, pos[sel])
            if len(poly):
                need = max(need, certificate_radius(float(np.hypot(*(poly - p).T).max())))
            last["poly"] = poly
        return need

    found = seek(dist, sp, certificate)
    mask = last["mask"]
    poly = last.get("poly")
    if found.reach is not None:  # uncertified: cut to what the search reached
        mask = mask & within(sensors, p, found.reach)
        if poly is not None:
            for normal, offset in disk_polygon(p, found.reach):
                poly = clip_halfplane(poly, normal, offset)
    return mask, poly, found.radius, found.certified
