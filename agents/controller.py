"""The controller interface: what a robot's control law is given each tick, and what it returns.

A *controller* is any object with ``decide(obs: Observation) -> Action``; a scenario names
the callable that builds one (``agents.controller = "MODULE:CALLABLE"``, per robot with
``[[agents.overrides]]``), called once per robot as ``CALLABLE(params: dict, info: Info)``.
Unset, a robot runs the built-in CVT law (:class:`diffmas.agents.control.CvtController`), through
this same interface.  ``info`` tells the factory the scenario's resolved ``[agents]`` table
(:attr:`Info.agents`) and the built-in law's settings (:attr:`Info.law`, a
:class:`ControlParams`).  What a user needs of this module, and the built-in law as a class
to subclass or wrap, are public in :mod:`diffmas.controllers`; ``docs/controllers.md`` is
the user's guide.

Each control tick the agent node (:mod:`diffmas.agents.node`) builds the robot's
:class:`Observation`, calls ``decide`` once, and passes the :class:`Action` through
:func:`act`: the action is checked (an :class:`Action`, a finite (2,) acceleration, a
finite spray ≥ 0; anything else is a :class:`ControllerFault` naming robot, tick and
simulated time), then the plant-side layers compose with it whatever the controller:
``agents.mobile = false`` holds the robot still, and with obstacle avoidance on the
repulsion of :func:`diffmas.agents.avoidance.compose` is added and the command clipped to a_max.
The result is held by the plant for one control period (zero-order hold).

Units: positions in domain lengths (Ω = [0, 1]²), velocities in lengths/s,
accelerations in lengths/s², times in simulated seconds, readings in ρ units, spray in
ρ/s (nodal rate).
"""

from __future__ import annotations

import functools
import importlib
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from math import isfinite
from types import MappingProxyType
from typing import Any, Literal, Protocol

import numpy as np

from diffmas.agents.avoidance import AvoidParams, Sensed, compose
from diffmas.agents.beacon_link import KeyedParams
from diffmas.agents.neighbours import SeekParams
from diffmas.world.radio_channel import ChannelConfig

DOMAIN: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (1.0, 1.0))
"""The domain Ω as ((x_min, y_min), (x_max, y_max)), domain lengths."""


@dataclass(frozen=True)
class Neighbour:
    """What the robot's radio last heard of one neighbour."""

    position: np.ndarray
    """(2,) where the neighbour was, length."""
    age: float
    """How old that position is at the observation's time, s (≥ 0)."""


@dataclass(slots=True)
class Observation:
    """What robot ``id`` knows at one control tick (every field read-only by contract: a
    frozen dataclass would cost a microsecond per field per tick).

    The neighbours are also given as arrays, in increasing id order, for controllers that
    vectorise: ``neighbour_ids`` (K,), ``neighbour_positions`` (K, 2) and
    ``neighbour_stamps`` (K,), the simulated time each position was true.
    """

    t: float
    """Simulated time of the tick, s."""
    tick: int
    """Control tick index (0, 1, ...)."""
    id: int
    """The robot's id."""
    position: np.ndarray
    """(2,) the robot's position (odometry), length."""
    velocity: np.ndarray
    """(2,) its velocity, length/s."""
    sensors: np.ndarray
    """(M, 2) the sensor positions (the mesh's interior nodes, C order), length."""
    readings: np.ndarray
    """(M,) the readings that reached this robot (a lost sample: the last one that came; 0 before any), ρ."""
    neighbour_ids: np.ndarray
    neighbour_positions: np.ndarray
    neighbour_stamps: np.ndarray
    obstacles: tuple[Sensed, ...] = ()
    """The obstacles it perceives (boundary within the sensing range); empty without avoidance."""

    @property
    def neighbours(self) -> dict[int, Neighbour]:
        """id → :class:`Neighbour` (position (2,), age in s), as its radio heard them."""
        ages = (self.t - self.neighbour_stamps).tolist()
        return {i: Neighbour(p, a) for i, p, a in zip(self.neighbour_ids.tolist(), self.neighbour_positions, ages)}


@dataclass(slots=True)
class Action:
    """A controller's decision, held for one control period.

    ``accel`` (2,) in lengths/s² (a tuple of two floats or a numpy array) and ``spray`` ≥ 0
    in ρ/s are what the plant applies.  The rest is for the diagnostics only (recorded in
    the command, shown in ``diag/comm``); the plant does not act on it.
    """

    accel: tuple[float, float] | np.ndarray
    spray: float
    target: tuple[float, float] | None = None
    """Where the robot steers to (default: its own position)."""
    cell: np.ndarray | None = None
    """(M,) bool: the sensors the robot believes it covers (default: none)."""
    cell_size: int = 0
    """The number of True entries of ``cell``."""
    radius: float = 0.0
    """The neighbour-search radius its belief rests on, length."""
    certified: bool = True
    """Whether that belief is certified (range-limited neighbour search)."""


CellModel = Literal["discrete", "polygon"]


@dataclass(frozen=True)
class CommParams:
    """How the robot hears (the agent node's settings; ``seek`` is also the built-in law's)."""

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
    """The built-in CVT law's settings, as the scenario resolves them (``[agents]`` kp, kv,
    spray_gain, mobile, cell; ``plant.intervals``; ``[comm]``; ``[avoidance]``)."""

    kp: float = 3.0
    """Position gain in a = kp (c − p) − kv v, 1/s²."""
    kv: float = 1.0
    """Velocity (damping) gain, 1/s."""
    spray_gain: float = 320.0
    """Spray rate = spray_gain · mean reading in the cell, 1/s."""
    mobile: bool = True
    cell: CellModel = "discrete"
    intervals: int = 30
    """The mesh's intervals per side (the polygon cell's centroid quadrature)."""
    comm: CommParams = CommParams()
    avoid: AvoidParams | None = None
    """Obstacle avoidance (None or disabled: the paper's law, untouched)."""


@dataclass(frozen=True)
class Info:
    """What a controller is told once, when it is built."""

    id: int
    """The robot's id, 0 ≤ id < n_robots."""
    n_robots: int
    domain: tuple[tuple[float, float], tuple[float, float]]
    """((x_min, y_min), (x_max, y_max)), length."""
    control_period: float
    """Seconds between ticks: how long an Action is held."""
    body_radius: float
    """The robot's disc radius, length."""
    rng: np.random.Generator
    """The robot's own random stream, derived from the scenario seed and its id: a
    stochastic controller that draws only from it is reproducible."""
    mobile: bool = True
    """False: the plant holds every robot still (``agents.mobile``), whatever its accel."""
    avoidance: AvoidParams | None = None
    """The avoidance layer's settings when it is on (None: off)."""
    agents: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """The scenario's resolved ``[agents]`` table, read-only, keys as in the scenario (kp, kv,
    spray_gain, start_time, control_period, mobile, cell, body_radius, ...; every default
    filled in; tables are read-only mappings, arrays tuples).  Empty when not built from a
    scenario."""
    law: ControlParams | None = None
    """The built-in law's settings as the scenario resolves them: what
    :class:`diffmas.controllers.Cvt` is built from (None: not built from a scenario)."""


class Controller(Protocol):
    """A robot's control law: called once per control tick."""

    def decide(self, obs: Observation) -> Action: ...


ControllerFactory = Callable[[dict[str, Any], Info], Controller]
"""``CALLABLE(params, info) -> controller``: builds one robot's controller."""


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller a robot runs: ``factory`` "MODULE:CALLABLE" (None: the built-in law)
    with ``params`` (the scenario's table, handed over as a dict)."""

    factory: str | None = None
    params: Mapping[str, Any] = field(default_factory=dict)
    key: str = "agents.controller"
    """The scenario key it comes from (for messages)."""

    @property
    def builtin(self) -> bool:
        return self.factory is None


class ControllerLoadError(ValueError):
    """A controller spec that does not name an importable callable (the message says why)."""


@functools.cache
def load_factory(spec: str) -> ControllerFactory:
    """The callable named by ``"MODULE:CALLABLE"`` (CALLABLE may be dotted: ``Class.build``).

    MODULE is imported as Python imports it, with the working directory on the path.
    Raises :class:`ControllerLoadError` naming what failed (the import error included)."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ControllerLoadError("expected \"MODULE:CALLABLE\", e.g. \"examples.controllers.gradient:climber\"")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # any failure while importing the user's module is bad input
        raise ControllerLoadError(f"cannot import {module_name!r}: {type(exc).__name__}: {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ControllerLoadError(f"module {module_name!r} has no attribute {attr!r}") from None
    if not callable(obj):
        raise ControllerLoadError(f"{spec} is a {type(obj).__name__}, not callable")
    return obj


def build(factory: ControllerFactory, spec: ControllerSpec, info: Info) -> Controller:
    """Call ``factory(params, info)`` and check it returned something with ``decide``;
    :class:`ControllerLoadError` (naming the exception) otherwise."""
    try:
        ctl = factory(dict(spec.params), info)
    except Exception as exc:  # the user's factory: whatever it raises is reported
        raise ControllerLoadError(f"{spec.factory}(params, info) raised {type(exc).__name__}: {exc}") from None
    if not callable(getattr(ctl, "decide", None)):
        raise ControllerLoadError(f"{spec.factory}(params, info) returned a {type(ctl).__name__} "
                                  "without a decide(obs) method")
    return ctl


class ControllerFault(RuntimeError):
    """A controller raised or returned something the plant cannot hold; the run stops."""


@dataclass(slots=True)
class Applied:
    """What is sent to the plant: the held command after every layer."""

    accel: tuple[float, float]
    spray: float
    action: Action
    unavoidable: int = 0
    """Avoidance: Ge & Cui unavoidable-collision cases (the command brakes at a_max)."""


@dataclass(frozen=True)
class Layers:
    """The plant-side layers composed with every controller's action."""

    mobile: bool = True
    avoid: AvoidParams | None = None
    """Avoidance on (None: off)."""


def fault(obs: Observation, what: str) -> ControllerFault:
    return ControllerFault(f"robot {obs.id}, tick {obs.tick} (t = {obs.t:.6g} s): controller {what}")


def _check_report(obs: Observation, action: Action) -> None:
    """The diagnostic fields must be what the command message can carry."""
    target, cell = action.target, action.cell
    if target is not None:
        try:
            tx, ty = target
            tx, ty = float(tx), float(ty)
        except (TypeError, ValueError):
            raise fault(obs, f"returned target {target!r}: not 2 numbers") from None
        if not (isfinite(tx) and isfinite(ty)):
            raise fault(obs, f"returned a non-finite target ({tx!r}, {ty!r})")
    radius = action.radius
    if not (isfinite(radius) and radius >= 0.0):
        raise fault(obs, f"returned radius {radius!r}: must be finite and >= 0")
    if cell is not None and (cell.shape if isinstance(cell, np.ndarray) else np.shape(cell)) != obs.readings.shape:
        raise fault(obs, f"returned a cell of shape {np.shape(cell)}, not {obs.readings.shape}")
    if not (isinstance(action.cell_size, (int, np.integer)) and action.cell_size >= 0):
        raise fault(obs, f"returned cell_size {action.cell_size!r}: must be an integer >= 0")


def act(controller: Controller, obs: Observation, layers: Layers) -> Applied:
    """One control tick of ``controller``: its action, checked, through the ``layers``.

    Raises :class:`ControllerFault` when the controller raises, returns something other
    than an :class:`Action`, a non-finite accel or a negative or non-finite spray."""
    try:
        action = controller.decide(obs)
    except Exception as exc:  # the user's code: whatever it raises stops the run, named
        raise fault(obs, f"raised {type(exc).__name__}: {exc}") from exc
    if not isinstance(action, Action):
        raise fault(obs, f"returned a {type(action).__name__}, not an Action")
    try:
        ax, ay = action.accel
        ax, ay = float(ax), float(ay)
        spray = float(action.spray)
    except (TypeError, ValueError):
        raise fault(obs, f"returned accel {action.accel!r}, spray {action.spray!r}: "
                         "not 2 numbers and a number") from None
    if not (isfinite(ax) and isfinite(ay)):
        raise fault(obs, f"returned a non-finite accel ({ax!r}, {ay!r})")
    if not (isfinite(spray) and spray >= 0.0):
        raise fault(obs, f"returned spray {spray!r}: must be finite and >= 0")
    _check_report(obs, action)
    if not layers.mobile:
        return Applied((0.0, 0.0), spray, action)
    if layers.avoid is None:
        return Applied((ax, ay), spray, action)
    a, unavoidable = compose(np.asarray(action.accel, dtype=float), obs.position, obs.velocity, obs.obstacles,
                             obs.neighbour_positions, layers.avoid)
    return Applied((float(a[0]), float(a[1])), spray, action, unavoidable)
