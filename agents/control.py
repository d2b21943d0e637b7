"""The built-in control law: cell → centroid → held command and spray (docs/model.md, Actuators).

:class:`CvtController` is the law behind the controller interface of
:mod:`diffmas.agents.controller`: the controller every robot runs unless its scenario names
another, and the law's one entry point.  The agent node calls it through
:func:`diffmas.agents.controller.act`, which checks its action and adds the plant-side
layers (a static swarm held still; with avoidance on, the repulsion of
:func:`diffmas.agents.avoidance.compose`, clipped to a_max).

Its decision is four steps, each a method a subclass may override (docs/controllers.md,
Reusing the built-in law): :meth:`CvtController.cell`, :meth:`CvtController.spray`,
:meth:`CvtController.target`, :meth:`CvtController.accel`.  :class:`Cvt` is the same law
built as a controller factory is, ``Cvt(params, info)``: the class a user subclasses (it is
public as :class:`diffmas.controllers.Cvt`).

Units: positions in domain units, accelerations in units/s², spray in ρ/s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from diffmas.agents.avoidance import safe_target
from diffmas.agents.centroid import weighted_centroid
from diffmas.agents.controller import Action, CommParams, ControlParams, Info, Observation
from diffmas.agents.neighbours import SeekParams, disk_polygon, seek, within
from diffmas.world.polygon import clip_halfplane, polygon_cell
from diffmas.world.voronoi import Mesh, cell_indices, certificate_radius

__all__ = ["Cell", "CommParams", "ControlParams", "Cvt", "CvtController"]


@dataclass(slots=True)
class Cell:
    """The Voronoi cell robot ``obs.id`` believes it covers at one tick: what the law's
    steps share (read-only by contract)."""

    position: np.ndarray
    """(2,) the robot's position as a float array, length."""
    mask: np.ndarray
    """(M,) bool: the sensors in the cell."""
    indices: np.ndarray
    """(K,) the same sensors' indices, ascending."""
    readings: np.ndarray
    """(K,) their readings, ``obs.readings[indices]``, ρ."""
    radius: float
    """The neighbour-search radius the cell rests on, length."""
    certified: bool
    """Whether the cell is certified (False: cut to what the range-limited search reached)."""
    polygon: np.ndarray | None = None
    """(V, 2) the cell's polygon when the range-limited search built it (``agents.cell =
    "polygon"``), None otherwise."""


class CvtController:
    """The built-in CVT law as a controller (:mod:`diffmas.agents.controller`): what the agent
    node runs, through :func:`diffmas.agents.controller.act`, unless the scenario names another.

    Built from the scenario's ``[agents]`` settings (``params``: kp, kv, spray_gain,
    mobile, cell, the neighbour search, avoidance), not from ``controller_params``.
    What the cells need of the sensor mesh is derived once and kept while
    ``obs.sensors`` is the same array (the node's, never changed in place).

    :meth:`decide` is :meth:`cell`, then :meth:`spray` and :meth:`target` of that cell, the
    target moved out of forbidden zones (avoidance on), then :meth:`accel` towards it: a
    subclass changes one step by overriding its method (``super()`` gives the built-in's)."""

    def __init__(self, params: ControlParams, info: Info | None = None) -> None:
        self.params, self.info = params, info
        self.seek = params.comm.seek
        self.avoid = params.avoid if params.avoid is not None and params.avoid.enabled else None
        """The avoidance settings when it is on (None: off)."""
        self._mesh: Mesh | None = None
        """What the cell's screen derives from the sensors, kept while they are the same array."""

    def decide(self, obs: Observation) -> Action:
        """One control update of robot ``obs.id``, before the avoidance layer (which
        :func:`diffmas.agents.controller.act` adds): the :meth:`cell`, its :meth:`spray`
        and :meth:`target`; with avoidance on (and the robot mobile) the target moved out of
        forbidden zones (:func:`diffmas.agents.avoidance.safe_target`, from the obstacles
        the robot perceives, ``obs.obstacles``); the :meth:`accel` towards it.  The Action
        reports the target, the cell's mask and size, its radius and certificate."""
        cell = self.cell(obs)
        spray = self.spray(obs, cell)
        target = self.target(obs, cell)
        av = self.avoid
        if av is not None and self.params.mobile:
            safe = safe_target(np.asarray(target, dtype=float), obs.obstacles, av, fallback=cell.position)
            target = (float(safe[0]), float(safe[1]))
        return Action(self.accel(obs, target), spray, target, cell.mask, len(cell.indices), cell.radius,
                      cell.certified)

    def cell(self, obs: Observation) -> Cell:
        """The robot's cell, from the known neighbours (``obs.neighbour_ids`` /
        ``obs.neighbour_positions``).  Broadcast (no neighbour search): from every one, and
        the radius is the one that certifies it.  Otherwise the incremental neighbour
        search of :func:`diffmas.agents.neighbours.seek` chooses the neighbours; an
        uncertified cell is cut to what the robot can certify."""
        sensors, me = obs.sensors, obs.id
        mesh = self._mesh
        if mesh is None or mesh.sensors is not sensors:
            mesh = self._mesh = Mesh.of(sensors)
        p = np.asarray(obs.position, dtype=float)
        poly = None
        if self.seek is None:
            mask, idx, radius = cell_indices(mesh, me, p, obs.neighbour_ids, obs.neighbour_positions)
            certified = True
        else:
            mask, poly, radius, certified = _sought_cell(self.params, sensors, me, p, obs.neighbour_ids,
                                                         obs.neighbour_positions, self.seek)
            idx = np.flatnonzero(mask)
        # Indexing by the (ascending) indices picks the same values in the same order as the
        # mask would, so sums and products are the same to the bit, at a fraction of the cost.
        return Cell(p, mask, idx, obs.readings[idx], float(radius), bool(certified), poly)

    def spray(self, obs: Observation, cell: Cell) -> float:
        """The spray rate, ρ/s: spray_gain · mean(readings in the cell), ≥ 0 (0 for an empty cell)."""
        size = len(cell.indices)
        return self.params.spray_gain * max(float(np.add.reduce(cell.readings)) / size, 0.0) if size else 0.0

    def target(self, obs: Observation, cell: Cell) -> tuple[float, float]:
        """Where the robot steers to (before avoidance moves it out of forbidden zones): the
        centroid of the cell weighted by the readings clipped at 0 (``agents.cell =
        "polygon"``: of the clipped polygon cell, by quadrature); the robot's own position
        when the cell holds no positive reading.  Length."""
        params, p = self.params, cell.position
        if params.cell == "polygon":
            poly = polygon_cell(p, obs.neighbour_positions) if cell.polygon is None else cell.polygon
            c = weighted_centroid(poly, obs.readings, params.intervals, fallback=p)
            return float(c[0]), float(c[1])
        w = np.maximum(cell.readings, 0.0)
        wsum = float(np.add.reduce(w))
        if not wsum > 0.0:
            return float(p[0]), float(p[1])
        # The division in floats: the same IEEE quotient as numpy's.
        cx, cy = (w @ obs.sensors[cell.indices]).tolist()
        return cx / wsum, cy / wsum

    def accel(self, obs: Observation, target: tuple[float, float]) -> tuple[float, float] | np.ndarray:
        """The acceleration held until the next update, length/s²: a = kp (target − p) − kv v,
        damping included; (0, 0) when ``agents.mobile`` is false.  With avoidance on, a (2,)
        array (the layer adds F_rep to it); otherwise two floats."""
        params = self.params
        if not params.mobile:
            return (0.0, 0.0)
        if self.avoid is not None:
            return (params.kp * (np.asarray(target, dtype=float) - np.asarray(obs.position, dtype=float))
                    - params.kv * np.asarray(obs.velocity, dtype=float))
        # Plain floats: the same IEEE operations as numpy on (2,) arrays, without its overhead.
        tx, ty = target
        (px, py), (vx, vy) = np.asarray(obs.position, dtype=float).tolist(), np.asarray(obs.velocity,
                                                                                        dtype=float).tolist()
        return (params.kp * (tx - px) - params.kv * vx, params.kp * (ty - py) - params.kv * vy)


def law_of(info: Info) -> ControlParams:
    """The built-in law's settings for a controller built with ``info``: the scenario's
    (``info.law``), or without a scenario the defaults with ``info``'s mobility, avoidance
    and control period."""
    if info.law is not None:
        return info.law
    return ControlParams(mobile=info.mobile, avoid=info.avoidance, comm=CommParams(period=info.control_period))


class Cvt(CvtController):
    """The built-in CVT law, built as a controller factory is: ``Cvt(params, info)``.

    With no method overridden it decides exactly what the built-in law decides (bit for
    bit), from the scenario's settings (``info.law``: ``[agents]`` kp, kv, spray_gain,
    mobile, cell; ``[comm]``; ``[avoidance]``).  ``agents.controller =
    "diffmas.controllers:Cvt"`` names it.

    To change one thing, subclass it and override one step — :meth:`cell`, :meth:`spray`,
    :meth:`target`, :meth:`accel` — or :meth:`decide` to change the whole Action
    (``super().decide(obs)`` first).  ``controller_params`` (``params``) are the keys of
    :attr:`defaults`, the subclass's own, merged into :attr:`options`; any other key is
    refused (a ValueError, reported as bad input)."""

    defaults: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    """The ``controller_params`` this controller takes, with their defaults (the built-in
    law: none)."""

    def __init__(self, params: Mapping[str, Any], info: Info) -> None:
        unknown = set(params) - set(self.defaults)
        if unknown:
            raise ValueError(f"unknown controller_params {sorted(unknown)}; known: {sorted(self.defaults)}")
        self.options: dict[str, Any] = {**self.defaults, **params}
        """``controller_params`` over :attr:`defaults`."""
        super().__init__(law_of(info), info)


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
