"""The built-in control law: cell → centroid → held command and spray (docs/model.md, Actuators).

:func:`law` is the pure law; :class:`CvtController` is the same law behind the
controller interface of :mod:`diffmas.agents.controller` — the controller every robot runs
unless its scenario names another.  :func:`decide` is the law followed by the
avoidance layer (:func:`diffmas.agents.avoidance.compose`), what the agent node does for the
built-in controller, for callers that want the whole decision in one call.

Units: positions in domain units, accelerations in units/s², spray in ρ/s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from diffmas.agents.avoidance import AvoidParams, Sensed, compose, safe_target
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
    """How the robot hears (used by the agent node; :func:`decide` takes ``seek`` explicitly)."""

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


@dataclass(frozen=True)
class Decision:
    acceleration: tuple[float, float]
    spray: float
    target: tuple[float, float]
    cell_size: int
    radius: float = 0.0
    """The neighbour-search radius the cell was certified at (or gave up at), length."""
    certified: bool = True
    used: int = 0
    """Known neighbours within the radius (those the cell was built from)."""
    cell: np.ndarray | None = None
    """(M,) bool: the sensors of the robot's (believed) discrete cell."""
    unavoidable: int = 0
    """Ge & Cui unavoidable-collision cases (the command brakes at a_max)."""


def law(
    params: ControlParams,
    sensors: np.ndarray,
    readings: np.ndarray,
    me: int,
    position: np.ndarray,
    velocity: np.ndarray,
    neighbour_ids: np.ndarray,
    neighbour_positions: np.ndarray,
    seek_params: SeekParams | None = None,
    obstacles: Sequence[Sensed] = (),
) -> Decision:
    """One control update of robot ``me`` by the CVT law, before the avoidance layer.

    sensors (M, 2) and readings (M,) are the mesh; position/velocity (2,) the robot's
    own state; neighbour_ids (K,) / neighbour_positions (K, 2) what it knows of others.
    The acceleration a = kp (c − p) − kv v is held whole (damping included) until
    the next update; the spray is spray_gain · mean(readings in the cell), ≥ 0.

    ``seek_params`` None (broadcast): the cell is built from every known neighbour and
    the reported radius is the one that certifies it.  Otherwise the incremental
    neighbour search of :func:`diffmas.agents.neighbours.seek` chooses the neighbours; an
    uncertified cell is cut to what the robot can certify.

    With avoidance on (``params.avoid``), ``obstacles`` are those the robot perceives:
    the target is moved out of forbidden zones (:func:`diffmas.agents.avoidance.safe_target`) and
    the acceleration is a (2,) array for the layer to add F_rep to.
    """
    acc, spray, target, cell, size, radius, certified, used = _law(
        params, sensors, readings, me, position, velocity, neighbour_ids, neighbour_positions, seek_params, obstacles)
    return Decision(acceleration=acc, spray=spray, target=target, cell_size=size,  # type: ignore[arg-type]
                    radius=radius, certified=certified, used=used, cell=cell)


_Law = tuple["tuple[float, float] | np.ndarray", float, tuple[float, float], np.ndarray, int, float, bool, int]
"""(acceleration, spray, target, cell mask, cell size, radius, certified, neighbours used)."""


def _law(params: ControlParams, sensors: np.ndarray, readings: np.ndarray, me: int, position: np.ndarray,
         velocity: np.ndarray, neighbour_ids: np.ndarray, neighbour_positions: np.ndarray,
         seek_params: SeekParams | None, obstacles: Sequence[Sensed], mesh: Mesh | None = None) -> _Law:
    """:func:`law` as a plain tuple (what :class:`Decision` and the controller's Action are built from);
    ``mesh``: the :class:`diffmas.world.voronoi.Mesh` of ``sensors``, if the caller keeps one."""
    p = np.asarray(position, dtype=float)
    poly = None
    if seek_params is None:
        cell, idx, radius = cell_indices(mesh if mesh is not None else sensors, me, p, neighbour_ids,
                                         neighbour_positions)
        certified, used = True, len(neighbour_ids)
    else:
        cell, poly, radius, certified, used = _sought_cell(params, sensors, me, p, neighbour_ids,
                                                           neighbour_positions, seek_params)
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
    av = params.avoid if params.avoid is not None and params.avoid.enabled else None
    acc: tuple[float, float] | np.ndarray
    if not params.mobile:
        acc = (0.0, 0.0)
    elif av is None:
        # Plain floats: the same IEEE operations as numpy on (2,) arrays, without its overhead.
        (px, py), (vx, vy) = p.tolist(), np.asarray(velocity, dtype=float).tolist()
        acc = (params.kp * (tx - px) - params.kv * vx, params.kp * (ty - py) - params.kv * vy)
    else:
        target = safe_target(np.asarray(target, dtype=float), obstacles, av, fallback=p)
        tx, ty = float(target[0]), float(target[1])
        acc = params.kp * (target - p) - params.kv * np.asarray(velocity, dtype=float)
    return acc, spray, (tx, ty), cell, size, float(radius), bool(certified), int(used)


def decide(
    params: ControlParams,
    sensors: np.ndarray,
    readings: np.ndarray,
    me: int,
    position: np.ndarray,
    velocity: np.ndarray,
    neighbour_ids: np.ndarray,
    neighbour_positions: np.ndarray,
    seek_params: SeekParams | None = None,
    obstacles: Sequence[Sensed] = (),
) -> Decision:
    """:func:`law` and then, with avoidance on and the robot mobile, the avoidance layer:
    a = kp (c − p) − kv v + F_rep (:mod:`diffmas.agents.avoidance`), clipped to a_max."""
    d = law(params, sensors, readings, me, position, velocity, neighbour_ids, neighbour_positions, seek_params,
            obstacles)
    av = params.avoid if params.avoid is not None and params.avoid.enabled else None
    if av is None or not params.mobile:
        return d
    a, unavoidable = compose(np.asarray(d.acceleration, dtype=float), np.asarray(position, dtype=float),
                             np.asarray(velocity, dtype=float), obstacles, neighbour_positions, av)
    return dataclasses.replace(d, acceleration=(float(a[0]), float(a[1])), unavoidable=unavoidable)


class CvtController:
    """The built-in law (:func:`law`) as a controller (:mod:`diffmas.agents.controller`).

    Built from the scenario's ``[agents]`` settings (``params``: kp, kv, spray_gain,
    mobile, cell, the neighbour search, avoidance), not from ``controller_params``.
    What the cells need of the sensor mesh is derived once and kept while
    ``obs.sensors`` is the same array (the node's, never changed in place)."""

    def __init__(self, params: ControlParams, info: Info | None = None) -> None:
        self.params, self.info = params, info
        self.seek = params.comm.seek
        self._mesh: Mesh | None = None
        """What the cell's screen derives from the sensors, kept while they are the same array."""

    def decide(self, obs: Observation) -> Action:
        mesh = self._mesh
        if mesh is None or mesh.sensors is not obs.sensors:
            mesh = self._mesh = Mesh.of(obs.sensors)
        acc, spray, target, cell, size, radius, certified, _used = _law(
            self.params, obs.sensors, obs.readings, obs.id, obs.position, obs.velocity, obs.neighbour_ids,
            obs.neighbour_positions, self.seek, obs.obstacles, mesh)
        return Action(acc, spray, target, cell, size, radius, certified)


def _sought_cell(params: ControlParams, sensors: np.ndarray, me: int, p: np.ndarray, ids: np.ndarray,
                 pos: np.ndarray, sp: SeekParams) -> tuple[np.ndarray, np.ndarray | None, float, bool, int]:
    """The cell by incremental neighbour search: (mask, polygon or None, radius, certified, used)."""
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
    return mask, poly, found.radius, found.certified, int(found.selected.sum())
