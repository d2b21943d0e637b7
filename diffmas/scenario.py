"""Scenario schema and the strict scenario loader (the one config builder).

A *scenario* fully describes a run: the plant (diffusion field, sources), the
sensors, the actuator robots, their communication, the clock and the recorder.
It is read from a TOML file, optionally modified by ``--set KEY=VALUE``
overrides, and validated strictly:

* unknown keys are errors that name the key and suggest the nearest valid one;
* every value is type- and range-checked, the message gives key, value, bound
  and unit -- bounds and units come from the ``msgspec.Meta`` of the fields
  below, never from a second table;
* cross-field rules (exactly one agent layout, times that are whole multiples
  of the plant step, a stable explicit time step) are checked once, here.

Units: lengths are in *domain lengths* (the domain is the unit square
Omega = [0, 1]^2), times in simulated seconds unless marked "wall", the field
rho in its own (arbitrary) concentration units.

Public API: the frozen Structs (:class:`Scenario` and its sections),
:class:`ScenarioError`, :func:`load_scenario`, :func:`scenario_from_dict`,
:func:`scenario_to_dict`, :func:`schema_rows` / :func:`schema_markdown`
(the key reference used by ``scenarios/README.md``).
"""

import contextvars
import difflib
import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Annotated, Any, Literal, Optional, Union

import msgspec
import msgspec.inspect as mi
from msgspec import Meta

from bus.seeds import stream
from bus.shapes import polygon_area2

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

__all__ = [
    "AgentConfig",
    "AvoidanceConfig",
    "ObstacleConfig",
    "ClockConfig",
    "BlackoutConfig",
    "CommConfig",
    "FaultsConfig",
    "KillConfig",
    "LinkOverrideConfig",
    "LossConfig",
    "SensorLinkConfig",
    "PlantConfig",
    "RecorderConfig",
    "Scenario",
    "ScenarioError",
    "SensorConfig",
    "Source",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "schema_markdown",
    "schema_rows",
]

# --------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------


def _m(description: str, unit: Optional[str] = None, **constraints: Any) -> Meta:
    """A field's Meta: constraints, a description, and its unit in ``extra``."""
    extra = {"unit": unit} if unit else None
    return Meta(description=description, extra=extra, **constraints)


_Coord = Annotated[float, Meta(ge=0, le=1, extra={"unit": "length"})]
"""One coordinate in the unit-square domain (domain lengths)."""

_Point = tuple[_Coord, _Coord]
"""A point (x, y) in Omega = [0, 1]^2 (domain lengths)."""


class Source(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A pollutant point source releasing ``rate * exp(-decay * t)``.

    Nodal-rate convention: the release is added directly to d(rho)/dt at the
    interior node nearest to ``position`` (rounding halves up).
    """

    position: Annotated[_Point, _m("source location [x, y]", "length")]
    rate: Annotated[float, _m("initial release rate (nodal rate, added to d(rho)/dt)", "rho/s", ge=0)]
    decay: Annotated[float, _m("exponential decay rate of the release", "1/s", ge=0)]


_DEFAULT_SOURCES = (Source(position=(0.75, 0.35), rate=20.0, decay=1.0),)


class ClockConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How simulated time advances."""

    mode: Annotated[
        Literal["lockstep", "realtime"],
        _m("lockstep: reproducible barrier per tick; realtime: plant follows the wall clock"),
    ] = "lockstep"
    rate: Annotated[float, _m("simulated seconds per wall second (realtime only)", "x wall clock", gt=0)] = 1.0
    barrier_timeout: Annotated[
        float, _m("how long an agent may be late for a tick before it is dropped", "wall s", gt=0)
    ] = 10.0


class PlantConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The diffusion field d(rho)/dt = k lap(rho) + sources - sprays on [0, 1]^2."""

    diffusivity: Annotated[float, _m("diffusion coefficient k", "length^2/s", gt=0)] = 0.01
    boundary: Annotated[
        Literal["neumann", "dirichlet"], _m("neumann: zero flux; dirichlet: rho = 0 on the edge")
    ] = "neumann"
    intervals: Annotated[
        int, _m("grid intervals per side; h = 1/intervals, (intervals-1)^2 interior nodes", ge=2, le=2048)
    ] = 30
    dt: Annotated[float, _m("plant time step", "s", gt=0)] = 0.002
    integrator: Annotated[Literal["euler", "rk4"], _m("time integrator (explicit)")] = "rk4"
    sources: Annotated[tuple[Source, ...], _m("pollutant point sources ([[plant.sources]] tables)")] = (
        _DEFAULT_SOURCES
    )

    @property
    def h(self) -> float:
        """Grid spacing (domain lengths)."""
        return 1.0 / self.intervals


class SensorConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The static sensor mesh: one sensor per interior node."""

    clip_negative: Annotated[bool, _m("a sensor reads max(rho, 0)")] = True
    noise_std: Annotated[float, _m("std of additive Gaussian reading noise (seeded)", "rho", ge=0)] = 0.0


_Grid = Annotated[int, Meta(ge=1, le=40)]
_Positions = Annotated[tuple[_Point, ...], Meta(min_length=1)]


class AgentConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The actuator robots: layout, dynamics gains and control law settings.

    Exactly one of ``grid`` and ``positions`` must be set (checked by
    :class:`Scenario`).
    """

    grid: Annotated[Optional[_Grid], _m("n for an n x n grouping (robot id = a*n + b)")] = None
    positions: Annotated[Optional[_Positions], _m("explicit initial positions [[x, y], ...]", "length")] = None
    mobile: Annotated[bool, _m("robots move (false: static baseline, spray only)")] = True
    kp: Annotated[float, _m("position gain k_p in a = k_p (c - p) - k_v v", "1/s^2", ge=0)] = 3.0
    kv: Annotated[float, _m("velocity (damping) gain k_v", "1/s", ge=0)] = 1.0
    spray_gain: Annotated[float, _m("k_pr: spray rate = k_pr * mean reading in the cell", "1/s", ge=0)] = 320.0
    start_time: Annotated[float, _m("robots do nothing before this time", "s", ge=0)] = 0.4
    control_period: Annotated[float, _m("time between control updates (command held between)", "s", gt=0)] = 0.2
    cell: Annotated[
        Literal["discrete", "polygon"],
        _m("discrete: Voronoi cell over sensor nodes; polygon: exact clipped cell"),
    ] = "discrete"
    body_radius: Annotated[
        float, _m("robot disc radius: collisions with obstacles and other robots", "length", gt=0, le=0.2)
    ] = 0.015
    start_jitter: Annotated[
        float, _m("each start position moves by a uniform offset in [-j, j]^2 from the seed (clamped to [0, 1]^2)",
                  "length", ge=0, le=0.2)
    ] = 0.0


_Prob = Annotated[float, Meta(ge=0, le=1)]
_AgentIndex = Annotated[int, Meta(ge=0)]
_Delay = Annotated[float, Meta(ge=0, extra={"unit": "s"})]


class LossConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A loss model of a simulated link (DESIGN §3; decisions are pure functions of the
    seed and the message identity, so a lossy run reproduces bit for bit)."""

    model: Annotated[
        Literal["none", "bernoulli", "gilbert-elliott"],
        _m("none; bernoulli: each message lost with probability p; gilbert-elliott: two-state bursty loss"),
    ] = "none"
    p: Annotated[float, _m("bernoulli: probability a message is lost", "probability", ge=0, le=1)] = 0.0
    p_gb: Annotated[
        float, _m("gilbert-elliott: P(good -> bad) per message of a link", "probability", ge=0, le=1)
    ] = 0.0
    p_bg: Annotated[
        float, _m("gilbert-elliott: P(bad -> good) per message (mean burst = 1/p_bg)", "probability", ge=0, le=1)
    ] = 1.0
    loss_good: Annotated[
        float, _m("gilbert-elliott: probability of loss in the good state", "probability", ge=0, le=1)
    ] = 0.0
    loss_bad: Annotated[
        float, _m("gilbert-elliott: probability of loss in the bad state", "probability", ge=0, le=1)
    ] = 1.0


class SensorLinkConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The sensor -> agent samples: applied by each receiving agent; a missing reading is
    replaced by the last reading of that sensor that arrived (0 before any)."""

    loss: LossConfig = msgspec.field(default_factory=LossConfig)
    latency: Annotated[float, _m("delay of every sample (arrives at the first tick after)", "s", ge=0)] = 0.0
    jitter: Annotated[float, _m("extra random delay, uniform in [0, jitter)", "s", ge=0)] = 0.0


class LinkOverrideConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A per-link override of the beacon channel ([[comm.links]]; later entries win)."""

    sender: Annotated[Optional[_AgentIndex], _m("beacons from this agent (unset: from any)")] = None
    receiver: Annotated[Optional[_AgentIndex], _m("beacons to this agent (unset: to any)")] = None
    loss: Annotated[Optional[LossConfig], _m("loss model on these links (unset: comm.loss)")] = None
    latency: Annotated[Optional[_Delay], _m("latency on these links (unset: comm.latency)", "s")] = None
    jitter: Annotated[Optional[_Delay], _m("jitter on these links (unset: comm.jitter)", "s")] = None


class CommConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How robots learn their neighbours' positions: the simulated radio (MODEL §4).

    The medium lives in the plant: every live robot's radio sends one beacon per tick
    (its odometry); the channel below decides who hears it, and when.
    """

    mode: Annotated[
        Literal["broadcast", "range"],
        _m("broadcast: every robot hears every beacon; range: only robots within comm.range, "
           "with incremental neighbour search"),
    ] = "broadcast"
    range: Annotated[float, _m("range mode: a beacon reaches robots within this distance", "length", gt=0)] = 0.5
    search_start: Annotated[float, _m("range mode: first neighbour-search radius", "length", gt=0)] = 0.1
    search_step: Annotated[
        float, _m("range mode: search radius increment until the cell is certified", "length", gt=0)
    ] = 0.05
    expiry: Annotated[float, _m("a neighbour not heard from for longer is forgotten", "s", gt=0)] = 1.0
    latency: Annotated[float, _m("beacon delay (arrives at the first tick after)", "s", ge=0)] = 0.0
    jitter: Annotated[float, _m("extra random beacon delay, uniform in [0, jitter)", "s", ge=0)] = 0.0
    loss: LossConfig = msgspec.field(default_factory=LossConfig)
    links: Annotated[
        tuple[LinkOverrideConfig, ...], _m("per-link overrides of loss/latency/jitter ([[comm.links]] tables)")
    ] = ()
    sensors: SensorLinkConfig = msgspec.field(default_factory=SensorLinkConfig)
    diagnostics: Annotated[bool, _m("publish diag/comm every tick (recorded in the MCAP)")] = True
    beacons: Annotated[
        Literal["plant", "keyed"],
        _m("how beacons travel: plant: inside each robot's state message from the plant's medium; "
           "keyed: robot to robot over Zenoh on spatial keys beacon/<cx>/<cy>/<id>, each robot "
           "subscribed to the cells within its range (the medium still decides who hears what)"),
    ] = "plant"
    beacon_cell: Annotated[
        float, _m("keyed: side of the spatial cells beacons are keyed by", "length", gt=0, le=1)
    ] = 0.05
    beacon_wait: Annotated[
        float, _m("keyed: wall time a robot waits for an expected beacon before acting without it", "wall s", gt=0)
    ] = 2.0


class KillConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Kill an agent's process (SIGKILL) once the plant reports time >= at."""

    agent: Annotated[_AgentIndex, _m("the agent to kill")]
    at: Annotated[float, _m("simulated time of the kill (a multiple of plant.dt)", "s", ge=0)]


class BlackoutConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """An agent's radio is off (sends and hears nothing, sensor samples included) in [start, end)."""

    agent: Annotated[_AgentIndex, _m("the agent whose radio goes dark")]
    start: Annotated[float, _m("start of the blackout", "s", ge=0)]
    end: Annotated[float, _m("end of the blackout (exclusive), > start", "s", gt=0)]


class FaultsConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Injected faults: agent crashes and radio blackouts."""

    kill: Annotated[tuple[KillConfig, ...], _m("agents to kill: [{agent = 3, at = 2.0}, ...]")] = ()
    blackout: Annotated[
        tuple[BlackoutConfig, ...], _m("radio blackouts: [{agent = 1, start = 1.0, end = 2.0}, ...]")
    ] = ()


_Vec = tuple[float, float]


class ObstacleConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """An obstacle ([[obstacles]]): a shape at ``position``, static or moving (MODEL §5).

    Static unless ``velocity`` (constant velocity from ``start``) or ``waypoints``
    (followed at ``speed`` from ``position``; ``loop`` returns to it) is set.  Positions
    may lie outside [0, 1]^2 (a vessel entering the area).
    """

    shape: Annotated[
        Literal["circle", "rectangle", "chamfered", "polygon"],
        _m("circle (radius); rectangle (size, angle); chamfered rectangle (size, chamfer, angle); "
           "polygon (vertices, angle)"),
    ]
    position: Annotated[_Vec, _m("reference point (centre) at the start [x, y]", "length")]
    radius: Annotated[float, _m("circle: radius", "length", ge=0)] = 0.0
    size: Annotated[Optional[tuple[Annotated[float, Meta(gt=0)], Annotated[float, Meta(gt=0)]]],
                    _m("rectangle/chamfered: [width, height] before rotation", "length")] = None
    chamfer: Annotated[float, _m("chamfered: leg of the 45-degree corner cut (< half the shorter side)",
                                 "length", ge=0)] = 0.0
    vertices: Annotated[tuple[_Vec, ...], _m("polygon: vertices [[x, y], ...] relative to position", "length")] = ()
    angle: Annotated[float, _m("heading: rotation about position, counter-clockwise", "deg")] = 0.0
    risk: Annotated[float, _m("risk coefficient n of the fractional danger map (static obstacles)", ge=0.1, le=10)] = 2.0
    velocity: Annotated[Optional[_Vec], _m("constant velocity [vx, vy] from start", "length/s")] = None
    waypoints: Annotated[tuple[_Vec, ...], _m("points visited after position, in order", "length")] = ()
    speed: Annotated[float, _m("waypoints: speed along the path", "length/s", ge=0)] = 0.0
    loop: Annotated[bool, _m("waypoints: after the last, return to position and repeat")] = False
    start: Annotated[float, _m("time the motion begins (waits at position before)", "s", ge=0)] = 0.0


class AvoidanceConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Obstacle avoidance in the robots' command law a = f - k_v v + F_rep (MODEL §5).

    Active only in a scenario with [[obstacles]] (without, the paper's law runs
    unchanged).  Moving obstacles and known neighbours: Ge & Cui dynamic field; static
    obstacles: the fractional danger map.
    """

    enabled: Annotated[bool, _m("false: robots ignore obstacles (collisions are still detected)")] = True
    a_max: Annotated[float, _m("robot's maximum acceleration (braking; commands are clipped to it)",
                               "length/s^2", gt=0)] = 4.0
    rho0: Annotated[float, _m("Ge & Cui influence range rho_0", "length", gt=0)] = 0.12
    eta: Annotated[float, _m("Ge & Cui gain eta (F = eta / rho^2)", "length^3/s^2", ge=0)] = 0.002
    r_min: Annotated[float, _m("danger map: U = 1 within r_min of a boundary", "grid spacings h", gt=0)] = 1.0
    r_max: Annotated[float, _m("danger map: U = 0 beyond r_max (> r_min)", "grid spacings h", gt=0)] = 20.0
    threshold: Annotated[float, _m("danger level at and above which a zone is forbidden", gt=0, le=1)] = 0.8
    danger_gain: Annotated[float, _m("repulsion F = -danger_gain * grad U", "length^2/s^2", ge=0)] = 0.3
    margin: Annotated[float, _m("extra distance a moved centroid target keeps from a forbidden zone",
                                "length", ge=0)] = 0.02
    keep_clear: Annotated[bool, _m("robots repel known neighbours (discs of agents.body_radius) too")] = True
    sensing_range: Annotated[float, _m("robots perceive obstacles whose boundary is this close", "length",
                                       gt=0)] = 0.3
    lookahead: Annotated[float, _m("seconds of a moving obstacle's path (at its velocity) kept free of "
                                   "centroid targets", "s", ge=0)] = 1.0
    twin: Annotated[bool, _m("also run the scenario without obstacles in-process, for the cost of avoiding")] = True


class RecorderConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The MCAP recorder."""

    enabled: Annotated[bool, _m("record the run to run.mcap")] = True


class Scenario(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A complete, validated run description.

    Constructing a Scenario directly (or with ``msgspec.structs.replace``)
    validates it exactly like the loader does and raises :class:`ScenarioError`
    (with ``file=None``) when it is invalid.
    """

    name: Annotated[str, _m("scenario name (used in outputs)", min_length=1)]
    seed: Annotated[int, _m("seed of every random choice of the run", ge=0)] = 0
    duration: Annotated[float, _m("simulated time of the run (a multiple of plant.dt)", "s", gt=0)] = 5.0
    clock: ClockConfig = msgspec.field(default_factory=ClockConfig)
    plant: PlantConfig = msgspec.field(default_factory=PlantConfig)
    sensors: SensorConfig = msgspec.field(default_factory=SensorConfig)
    agents: AgentConfig = msgspec.field(default_factory=AgentConfig)
    comm: CommConfig = msgspec.field(default_factory=CommConfig)
    faults: FaultsConfig = msgspec.field(default_factory=FaultsConfig)
    obstacles: Annotated[tuple[ObstacleConfig, ...], _m("obstacles ([[obstacles]] tables)")] = ()
    avoidance: AvoidanceConfig = msgspec.field(default_factory=AvoidanceConfig)
    recorder: RecorderConfig = msgspec.field(default_factory=RecorderConfig)

    def __post_init__(self) -> None:
        if _CONVERTING.get():
            # Built by msgspec.convert: field constraints already checked.
            _check_semantics(self)
        else:
            # Built directly in Python: revalidate everything via the loader.
            _revalidate(self)

    @property
    def n_agents(self) -> int:
        """Number of actuator robots."""
        if self.agents.grid is not None:
            return self.agents.grid**2
        return len(self.agents.positions or ())

    @property
    def initial_positions(self) -> list[tuple[float, float]]:
        """Initial robot positions (domain lengths), indexed by robot id.

        Grid layout: robot ``a*n + b`` starts at ((a+1)/(n+1), (b+1)/(n+1)).
        """
        n = self.agents.grid
        if n is not None:
            pts = [((a + 1) / (n + 1), (b + 1) / (n + 1)) for a in range(n) for b in range(n)]
        else:
            pts = [(float(x), float(y)) for x, y in self.agents.positions or ()]
        j = self.agents.start_jitter
        if j > 0.0:
            off = stream(self.seed, "start-jitter").uniform(-j, j, (len(pts), 2))
            pts = [(min(max(x + dx, 0.0), 1.0), min(max(y + dy, 0.0), 1.0)) for (x, y), (dx, dy) in zip(pts, off)]
        return pts

    @property
    def steps(self) -> int:
        """Number of plant steps of the run: duration / plant.dt."""
        return round(self.duration / self.plant.dt)

    @property
    def start_step(self) -> int:
        """Plant step at which robots start acting: agents.start_time / plant.dt."""
        return round(self.agents.start_time / self.plant.dt)

    @property
    def period_steps(self) -> int:
        """Plant steps per control period: agents.control_period / plant.dt."""
        return round(self.agents.control_period / self.plant.dt)


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------

KeyPath = tuple[Union[str, int], ...]
"""A key as a path: ('plant', 'sources', 0, 'rate') is plant.sources[0].rate."""

_NOVALUE: Any = object()
"""Marks a ScenarioError that concerns a key with no (or no relevant) value."""


def _key(path: KeyPath) -> str:
    """Dotted key of a path: ('plant', 'sources', 0, 'rate') -> plant.sources[0].rate."""
    out = ""
    for seg in path:
        out += f"[{seg}]" if isinstance(seg, int) else (f".{seg}" if out else str(seg))
    return out


def _fmt(value: Any, limit: int = 100) -> str:
    """A value as TOML-like text, for messages."""

    def go(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(go(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{" + ", ".join(f"{k} = {go(x)}" for k, x in v.items()) + "}"
        if isinstance(v, msgspec.Struct):
            return go(msgspec.to_builtins(v))
        if v is None:
            return "null"
        return str(v)

    text = go(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class ScenarioError(Exception):
    """A scenario could not be read or is invalid.

    Attributes:
        file: where the problem is: the scenario file as given, ``"--set"``
            (an override), ``"--seed"``, the ``source`` of
            :func:`scenario_from_dict`, or None (a Scenario built in Python).
        key: the dotted key at fault (``plant.sources[0].rate``), or None for
            file-level problems.
        value: the offending value, or None when there is none.
        detail: the message without the file prefix.
    """

    def __init__(
        self, file: Optional[str], key: Optional[str], value: Any, detail: str, path: Optional[KeyPath] = None
    ) -> None:
        self.file = file
        self.key = key
        self.value = None if value is _NOVALUE else value
        self.detail = detail
        self._raw_value = value
        self._path: KeyPath = path if path is not None else ()
        super().__init__(f"{file}: {detail}" if file else detail)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.file, self.key, self._raw_value, self.detail, self._path))

    def with_file(self, file: Optional[str]) -> "ScenarioError":
        """The same error attributed to another file."""
        return ScenarioError(file, self.key, self._raw_value, self.detail, self._path)


def _value_error(path: KeyPath, value: Any, problem: str, file: Optional[str] = None) -> ScenarioError:
    """An error about a key: ``key = value: problem`` (or ``key: problem``)."""
    key = _key(path)
    head = key if value is _NOVALUE else f"{key} = {_fmt(value)}"
    return ScenarioError(file, key, value, f"{head}: {problem}", path)


# --------------------------------------------------------------------------
# Type information (from the msgspec schema; the single source of bounds)
# --------------------------------------------------------------------------

_SCHEMA: mi.StructType = mi.type_info(Scenario)  # type: ignore[assignment]


def _unwrap(t: mi.Type) -> tuple[mi.Type, dict[str, Any]]:
    """Strip Metadata wrappers; return the bare type and merged extra info."""
    info: dict[str, Any] = {}
    while isinstance(t, mi.Metadata):
        info.update(t.extra or {})
        if t.extra_json_schema and "description" in t.extra_json_schema:
            info.setdefault("description", t.extra_json_schema["description"])
        t = t.type
    return t, info


def _non_none(t: mi.Type) -> list[mi.Type]:
    """Members of a (possibly union) type other than None."""
    t, _ = _unwrap(t)
    if isinstance(t, mi.UnionType):
        return [m for m in t.types if not isinstance(_unwrap(m)[0], mi.NoneType)]
    return [t]


def _fields(t: mi.StructType) -> dict[str, mi.Field]:
    return {f.encode_name: f for f in t.fields}


def _step(t: mi.Type, seg: Union[str, int]) -> Optional[mi.Type]:
    """The type found one path segment below type ``t`` (None: no such key)."""
    for m in _non_none(t):
        m, _ = _unwrap(m)
        if isinstance(seg, str) and isinstance(m, mi.StructType):
            f = _fields(m).get(seg)
            return f.type if f else None
        if isinstance(seg, int) and isinstance(m, mi.VarTupleType):
            return m.item_type
        if isinstance(seg, int) and isinstance(m, mi.TupleType):
            return m.item_types[seg] if 0 <= seg < len(m.item_types) else None
    return None


def _unit_of(t: mi.Type) -> Optional[str]:
    """The unit recorded in a type's Meta (or in a union member's), if any."""
    unit = _unwrap(t)[1].get("unit")
    for m in _non_none(t):
        unit = unit or _unwrap(m)[1].get("unit")
    return unit


def _type_at(path: KeyPath, schema: Optional[mi.StructType] = None) -> tuple[Optional[mi.Type], Optional[str]]:
    """Type at ``path`` in ``schema`` (default: the scenario's), and the innermost unit on the way."""
    t: Optional[mi.Type] = schema if schema is not None else _SCHEMA
    unit = None
    for seg in path:
        t = _step(t, seg) if t is not None else None
        if t is None:
            return None, unit
        unit = _unit_of(t) or unit
    return t, unit


def _num(x: float) -> str:
    return f"{x:g}"


def _bounds(t: mi.Type) -> str:
    """Constraint text of a bare type: '> 0', 'in [2, 2048]', 'non-empty', ..."""
    if isinstance(t, (mi.FloatType, mi.IntType)):
        lo = (t.ge, "[") if t.ge is not None else ((t.gt, "(") if t.gt is not None else None)
        hi = (t.le, "]") if t.le is not None else ((t.lt, ")") if t.lt is not None else None)
        if lo and hi:
            return f"in {lo[1]}{_num(lo[0])}, {_num(hi[0])}{hi[1]}"
        if lo:
            return f"{'>=' if lo[1] == '[' else '>'} {_num(lo[0])}"
        if hi:
            return f"{'<=' if hi[1] == ']' else '<'} {_num(hi[0])}"
    if isinstance(t, mi.LiteralType):
        return "one of " + ", ".join(_fmt(v) for v in t.values)
    if isinstance(t, mi.StrType) and t.min_length:
        return "non-empty"
    if isinstance(t, mi.VarTupleType) and t.min_length:
        return f"at least {_entries(t.min_length)}"
    return ""


def _describe(t: mi.Type, bounds: bool = True) -> str:
    """What a value of type ``t`` looks like, in TOML words (None is not TOML)."""
    members = _non_none(t)
    if len(members) > 1:
        return " or ".join(_describe(m, bounds) for m in members)
    t = _unwrap(members[0])[0]
    b = _bounds(t) if bounds or isinstance(t, mi.LiteralType) else ""
    if isinstance(t, mi.FloatType):
        return "a number" + (f" {b}" if b else "")
    if isinstance(t, mi.IntType):
        return "an integer" + (f" {b}" if b else "")
    if isinstance(t, mi.BoolType):
        return "true or false"
    if isinstance(t, mi.LiteralType):
        return b
    if isinstance(t, mi.StrType):
        return f"a {b} string" if b else "a string"
    if isinstance(t, mi.TupleType):
        return f"an array of {len(t.item_types)} numbers"
    if isinstance(t, mi.VarTupleType):
        item = _unwrap(t.item_type)[0]
        what = "tables" if isinstance(item, mi.StructType) else (
            "[x, y] pairs" if isinstance(item, mi.TupleType) else "values"
        )
        return f"an array of {what}" + (f" ({b})" if b else "")
    if isinstance(t, mi.StructType):
        return "a table"
    return "a valid value"


def _kind(v: Any) -> str:
    """The kind of a (TOML/JSON) value, for 'got ...' text."""
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, (list, tuple)):
        return f"an array of {_entries(len(v))}"
    if isinstance(v, Mapping):
        return "a table"
    if v is None:
        return "null"
    return f"a {type(v).__name__}"


def _base_ok(v: Any, t: mi.Type) -> bool:
    """Whether ``v`` has the right shape for bare type ``t`` (constraints aside)."""
    if isinstance(t, mi.FloatType):
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if isinstance(t, mi.IntType):
        return isinstance(v, int) and not isinstance(v, bool)
    if isinstance(t, mi.BoolType):
        return isinstance(v, bool)
    if isinstance(t, (mi.StrType, mi.LiteralType)):
        return isinstance(v, str)
    if isinstance(t, mi.TupleType):
        return isinstance(v, (list, tuple)) and len(v) == len(t.item_types)
    if isinstance(t, mi.VarTupleType):
        return isinstance(v, (list, tuple))
    if isinstance(t, mi.StructType):
        return isinstance(v, Mapping)
    if isinstance(t, mi.NoneType):
        return v is None
    return False


def _violates(v: Any, t: mi.Type) -> bool:
    """Whether a right-shaped ``v`` breaks a constraint of ``t``."""
    if isinstance(t, (mi.FloatType, mi.IntType)):
        if isinstance(v, float) and math.isnan(v):
            return True
        return (
            (t.ge is not None and v < t.ge)
            or (t.gt is not None and v <= t.gt)
            or (t.le is not None and v > t.le)
            or (t.lt is not None and v >= t.lt)
        )
    if isinstance(t, mi.LiteralType):
        return v not in t.values
    if isinstance(t, (mi.StrType, mi.VarTupleType)):
        return (t.min_length is not None and len(v) < t.min_length) or (
            t.max_length is not None and len(v) > t.max_length
        )
    return False


def _unit_text(unit: Optional[str]) -> str:
    return f" ({unit})" if unit else ""


def _problem(v: Any, t: mi.Type, unit: Optional[str], reason: str) -> str:
    """Explain why value ``v`` is not acceptable for type ``t``."""
    for m in _non_none(t):
        m = _unwrap(m)[0]
        if _base_ok(v, m):
            if _violates(v, m):
                if isinstance(m, mi.VarTupleType):
                    return f"must have {_bounds(m)}"
                return f"must be {_bounds(m)}{_unit_text(unit)}"
            return f"invalid value ({reason})"
    return f"expected {_describe(t)}{_unit_text(unit)}, got {_kind(v)}"


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------

_CONVERTING: contextvars.ContextVar[bool] = contextvars.ContextVar("diffmas_scenario_converting", default=False)

_MSGSPEC_MSG = re.compile(r"^(?P<reason>.*?)(?: - at `\$(?P<path>.*)`)?$", re.S)
_PATH_SEG = re.compile(r"\.([^.\[\]]+)|\[(\d+)\]")
_MISSING_FIELD = re.compile(r"Object missing required field `(?P<f>[^`]*)`")

RK4_STABILITY_LIMIT = 2.785293563405282 / 8
"""Largest stable k*dt/h^2 for classical RK4 on the 2-D 5-point Laplacian.

The Laplacian's spectrum reaches -8k/h^2; RK4's stability interval on the
negative real axis ends at -2.78529 (forward Euler's at -2, giving 1/4).
"""
EULER_STABILITY_LIMIT = 0.25
"""Largest stable k*dt/h^2 for forward Euler on the 2-D 5-point Laplacian."""

_MULTIPLE_RTOL = 1e-9


def _lookup(raw: Any, path: KeyPath) -> Any:
    """Value at ``path`` in a raw (dict/list) tree, or _NOVALUE."""
    for seg in path:
        if isinstance(seg, int) and isinstance(raw, (list, tuple)) and 0 <= seg < len(raw):
            raw = raw[seg]
        elif isinstance(seg, str) and isinstance(raw, Mapping) and seg in raw:
            raw = raw[seg]
        else:
            return _NOVALUE
    return raw


def _parse_msgspec_path(text: Optional[str]) -> KeyPath:
    out: list[Union[str, int]] = []
    for name, idx in _PATH_SEG.findall(text or ""):
        out.append(int(idx) if idx else name)
    return tuple(out)


def _translate(
    exc: msgspec.ValidationError,
    raw: Any,
    schema: Optional[mi.StructType] = None,
    error: Callable[[KeyPath, Any, str], ScenarioError] = _value_error,
    explain: Optional[Callable[[Any, str], Optional[str]]] = None,
) -> ScenarioError:
    """A msgspec ValidationError as an error with a dotted key, value and unit.

    ``schema`` and ``error`` let other strict files (sweeps) share this translation;
    ``explain(value, reason)`` may word a problem better than the generic text.
    """
    m = _MSGSPEC_MSG.match(str(exc))
    assert m is not None  # the pattern matches any text
    reason, path = m.group("reason"), _parse_msgspec_path(m.group("path"))
    missing = _MISSING_FIELD.match(reason)
    if missing:
        path = path + (missing.group("f"),)
        t, unit = _type_at(path, schema)
        want = _describe(t) + _unit_text(unit) if t is not None else "a value"
        return error(path, _NOVALUE, f"required key is missing; expected {want}")
    t, unit = _type_at(path, schema)
    value = _lookup(raw, path)
    if t is None or value is _NOVALUE:
        return error(path, value, f"invalid ({reason})")
    special = explain(value, reason) if explain is not None else None
    return error(path, value, special or _problem(value, t, unit, reason))


def _all_keys(t: mi.StructType = _SCHEMA, prefix: KeyPath = ()) -> Iterator[KeyPath]:
    """Every valid key path of the schema (array items as index 0)."""
    for f in t.fields:
        path = prefix + (f.encode_name,)
        yield path
        for m in _non_none(f.type):
            m = _unwrap(m)[0]
            if isinstance(m, mi.StructType):
                yield from _all_keys(m, path)
            elif isinstance(m, mi.VarTupleType) and isinstance(_unwrap(m.item_type)[0], mi.StructType):
                yield from _all_keys(_unwrap(m.item_type)[0], path + (0,))  # type: ignore[arg-type]


def _unknown_key(path: KeyPath, valid: Sequence[str], value: Any, file: Optional[str] = None) -> ScenarioError:
    """'unknown key a.b; did you mean a.c?' (nearest key of the same table)."""
    name = str(path[-1])
    prefix = path[:-1]
    match = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
    if match:
        hint = f"did you mean {_key(prefix + (match[0],))}?"
    else:
        elsewhere = [p for p in _all_keys() if p[-1] == name]
        if elsewhere:
            hint = f"did you mean {_key(elsewhere[0])}?"
        else:
            hint = "valid keys here: " + ", ".join(valid)
    return ScenarioError(file, _key(path), value, f"unknown key {_key(path)}; {hint}", path)


def _check_unknown(raw: Mapping[Any, Any], t: mi.StructType, prefix: KeyPath) -> None:
    """Reject keys the schema does not know, recursively, with a suggestion."""
    fields = _fields(t)
    for k, v in raw.items():
        if not isinstance(k, str) or k not in fields:
            raise _unknown_key(prefix + (str(k),), list(fields), v)
        for m in _non_none(fields[k].type):
            m = _unwrap(m)[0]
            if isinstance(m, mi.StructType) and isinstance(v, Mapping):
                _check_unknown(v, m, prefix + (k,))
            elif isinstance(m, mi.VarTupleType) and isinstance(v, (list, tuple)):
                item = _unwrap(m.item_type)[0]
                if isinstance(item, mi.StructType):
                    for i, x in enumerate(v):
                        if isinstance(x, Mapping):
                            _check_unknown(x, item, prefix + (k, i))


def _walk_floats(obj: Any, path: KeyPath) -> Iterator[tuple[KeyPath, float]]:
    """Every float in a validated struct tree, with its path."""
    if isinstance(obj, msgspec.Struct):
        for name in obj.__struct_fields__:
            yield from _walk_floats(getattr(obj, name), path + (name,))
    elif isinstance(obj, tuple):
        for i, x in enumerate(obj):
            yield from _walk_floats(x, path + (i,))
    elif isinstance(obj, float):
        yield path, obj


def _whole_steps(value: float, dt: float) -> Optional[int]:
    """value / dt if it is a whole number (within 1e-9 relative), else None."""
    ratio = value / dt
    if not math.isfinite(ratio):
        return None
    n = round(ratio)
    return n if abs(value - n * dt) <= _MULTIPLE_RTOL * max(abs(value), dt) else None


def _check_semantics(s: Scenario) -> None:
    """Cross-field rules; raise ScenarioError (file=None) on the first broken one."""
    for path, x in _walk_floats(s, ()):
        if not math.isfinite(x):
            raise _value_error(path, x, "must be finite")

    a = s.agents
    if a.grid is None and a.positions is None:
        raise _value_error(
            ("agents", "grid"),
            _NOVALUE,
            "not set; set exactly one of agents.grid (n for an n x n grid) or agents.positions ([[x, y], ...])",
        )
    if a.grid is not None and a.positions is not None:
        raise _value_error(
            ("agents", "grid"), a.grid, "agents.grid and agents.positions are both set; set exactly one"
        )

    dt = s.plant.dt
    for path, value, min_steps in (
        (("duration",), s.duration, 1),
        (("agents", "start_time"), a.start_time, 0),
        (("agents", "control_period"), a.control_period, 1),
    ):
        n = _whole_steps(value, dt)
        if n is None or n < min_steps:
            raise _value_error(path, value, f"must be a whole multiple of plant.dt = {_num(dt)} s")

    _check_comm_and_faults(s)
    _check_obstacles(s)

    limit = EULER_STABILITY_LIMIT if s.plant.integrator == "euler" else RK4_STABILITY_LIMIT
    h = s.plant.h
    courant = s.plant.diffusivity * dt / (h * h)
    if not courant <= limit:
        dt_max = limit * h * h / s.plant.diffusivity
        raise _value_error(
            ("plant", "dt"),
            dt,
            f"unstable with integrator {s.plant.integrator!r}: diffusivity*dt/h^2 = {courant:.4g} "
            f"exceeds {limit:.4g}; need plant.dt <= {dt_max:.4g} s (h = 1/{s.plant.intervals})",
        )


def _check_agent_id(path: KeyPath, agent: int, n: int) -> None:
    if agent >= n:
        raise _value_error(path, agent, f"no such agent; agent ids are 0..{n - 1} (n_agents = {n})")


def _check_comm_and_faults(s: Scenario) -> None:
    """[comm] and [faults]: agent ids exist, windows are windows, kills are in the run."""
    n = s.n_agents
    for i, link in enumerate(s.comm.links):
        for name in ("sender", "receiver"):
            agent = getattr(link, name)
            if agent is not None:
                _check_agent_id(("comm", "links", i, name), agent, n)
        if link.sender is not None and link.sender == link.receiver:
            raise _value_error(("comm", "links", i, "receiver"), link.receiver,
                               "a robot does not hear its own beacon; receiver must differ from sender")
    killed: dict[int, int] = {}
    for i, k in enumerate(s.faults.kill):
        _check_agent_id(("faults", "kill", i, "agent"), k.agent, n)
        if k.agent in killed:
            raise _value_error(("faults", "kill", i, "agent"), k.agent,
                               f"already killed by faults.kill[{killed[k.agent]}]")
        killed[k.agent] = i
        if not k.at < s.duration:
            raise _value_error(("faults", "kill", i, "at"), k.at,
                               f"must be < duration = {_num(s.duration)} s (the kill would never happen)")
        if _whole_steps(k.at, s.plant.dt) is None:
            raise _value_error(("faults", "kill", i, "at"), k.at, f"must be a whole multiple of plant.dt = {_num(s.plant.dt)} s")
    for i, b in enumerate(s.faults.blackout):
        _check_agent_id(("faults", "blackout", i, "agent"), b.agent, n)
        if not b.end > b.start:
            raise _value_error(("faults", "blackout", i, "end"), b.end,
                               f"must be > faults.blackout[{i}].start = {_num(b.start)} s")


def _check_obstacles(s: Scenario) -> None:
    """[[obstacles]]: each shape has what it needs, one kind of motion; [avoidance] r_max > r_min."""
    for i, o in enumerate(s.obstacles):
        here = ("obstacles", i)
        if o.shape == "circle" and not o.radius > 0:
            raise _value_error(here + ("radius",), o.radius, "a circle needs radius > 0 (length)")
        if o.shape in ("rectangle", "chamfered") and o.size is None:
            raise _value_error(here + ("size",), _NOVALUE, f"not set; a {o.shape} needs size = [width, height] (length)")
        if o.shape == "chamfered" and o.size is not None and not 0 < o.chamfer < min(o.size) / 2:
            raise _value_error(here + ("chamfer",), o.chamfer,
                               f"must be in (0, {_num(min(o.size) / 2)}) (half the shorter side of size, length)")
        if o.shape == "polygon":
            if len(o.vertices) < 3:
                raise _value_error(here + ("vertices",), list(o.vertices), "a polygon needs at least 3 vertices")
            if abs(polygon_area2(o.vertices)) < 1e-12:
                raise _value_error(here + ("vertices",), list(o.vertices), "the polygon has no area")
        if o.shape != "circle" and o.radius:
            raise _value_error(here + ("radius",), o.radius, f"only a circle has a radius (shape = {o.shape!r})")
        if o.velocity is not None and o.waypoints:
            raise _value_error(here + ("velocity",), list(o.velocity),
                               "set either velocity (constant velocity) or waypoints, not both")
        if o.waypoints and not o.speed > 0:
            raise _value_error(here + ("speed",), o.speed, "waypoints need speed > 0 (length/s)")
        if o.loop and not o.waypoints:
            raise _value_error(here + ("loop",), True, "loop needs waypoints")
    a = s.avoidance
    if not a.r_max > a.r_min:
        raise _value_error(("avoidance", "r_max"), a.r_max, f"must be > avoidance.r_min = {_num(a.r_min)} (grid spacings)")


def _convert(raw: Any) -> Scenario:
    """Validate a raw dict into a Scenario; ScenarioError with file=None."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(None, None, raw, f"expected a table of scenario keys, got {_kind(raw)}")
    _check_unknown(raw, _SCHEMA, ())
    token = _CONVERTING.set(True)
    try:
        return msgspec.convert(raw, Scenario)
    except msgspec.ValidationError as exc:
        raise _translate(exc, raw) from None
    finally:
        _CONVERTING.reset(token)


def _revalidate(s: Scenario) -> None:
    """Validate a Scenario built in Python by passing it through the loader."""
    try:
        builtins = msgspec.to_builtins(s)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(None, None, _NOVALUE, f"not a valid scenario: {exc}") from None
    _convert(builtins)


def _origin(err: ScenarioError, origins: Mapping[KeyPath, str], default: Optional[str]) -> Optional[str]:
    """The file to blame: the override that set the key (or a parent), else default."""
    path = err._path
    best, best_len = default, -1
    for p, label in origins.items():
        if len(p) > best_len and path[: len(p)] == p:
            best, best_len = label, len(p)
    return best


def _build(raw: Any, file: Optional[str], origins: Mapping[KeyPath, str]) -> Scenario:
    try:
        return _convert(raw)
    except ScenarioError as err:
        raise err.with_file(_origin(err, origins, file)) from None


# --------------------------------------------------------------------------
# Overrides (--set KEY=VALUE)
# --------------------------------------------------------------------------

_KEY_SEG = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.+\-/]*")
_SET = "--set"


def _parse_key(text: str, spec: str) -> KeyPath:
    """'plant.sources[0].rate' -> ('plant', 'sources', 0, 'rate')."""
    path: list[Union[str, int]] = []
    for part in text.split("."):
        m = _KEY_SEG.fullmatch(part)
        if not m:
            example = "expected e.g. plant.dt or plant.sources[0].rate"
            raise ScenarioError(_SET, text, _NOVALUE, f"{spec!r}: malformed key {text!r} ({example})")
        path.append(m.group(1))
        path.extend(int(i) for i in re.findall(r"\d+", m.group(2)))
    return tuple(path)


def _check_key(path: KeyPath, value: Any) -> None:
    """An override key must name a schema key (nearest-key suggestion if not)."""
    t: mi.Type = _SCHEMA
    for i, seg in enumerate(path):
        nxt = _step(t, seg)
        if nxt is None:
            here = _key(path[: i + 1])
            if isinstance(seg, str):
                structs = [_unwrap(m)[0] for m in _non_none(t)]
                valid = [f.encode_name for m in structs if isinstance(m, mi.StructType) for f in m.fields]
                if valid:
                    raise _unknown_key(path[: i + 1], valid, value, _SET)
            parent = _key(path[:i]) or "the scenario"
            raise ScenarioError(_SET, here, _NOVALUE, f"{here}: {parent} cannot be indexed here")
        t = nxt


def _parse_value(key: str, text: str) -> Any:
    """A TOML value; a bare word that is not valid TOML is taken as a string."""
    try:
        doc = tomllib.loads(f"v = {text}")
        if set(doc) == {"v"}:
            return doc["v"]
        problem = "more than one value"
    except tomllib.TOMLDecodeError as exc:
        if _BARE_WORD.fullmatch(text):
            return text
        problem = str(exc).replace("(at line 1, ", "(at ")
    hint = f' (quote strings: {key}="...")' if text[:1].isalpha() else ""
    raise ScenarioError(_SET, key, text, f"{key} = {text}: not a valid TOML value: {problem}{hint}")


def _default_builtin(path: KeyPath) -> Any:
    """The schema default at ``path`` (e.g. plant.sources), as plain data."""
    container, _ = _type_at(path[:-1])
    for m in _non_none(container) if container is not None else []:
        m = _unwrap(m)[0]
        if isinstance(m, mi.StructType):
            f = _fields(m).get(str(path[-1]))
            if f is not None and not f.required:
                return msgspec.json.decode(msgspec.json.encode(_field_default(f)))
    return None


def _assign(raw: dict[str, Any], path: KeyPath, value: Any) -> None:
    """Set ``raw[path] = value``, creating tables and default arrays on the way."""
    node: Any = raw
    for i, seg in enumerate(path):
        here = path[: i + 1]
        if isinstance(seg, int) and not 0 <= seg < len(node):
            problem = f"{_key(path[:i])} has {_entries(len(node))}"
            raise ScenarioError(_SET, _key(here), _NOVALUE, f"{_key(here)}: {problem}")
        if i == len(path) - 1:
            node[seg] = value
            return
        nxt = path[i + 1]
        if isinstance(seg, str) and seg not in node:
            node[seg] = {} if isinstance(nxt, str) else _default_builtin(here)
        child = node[seg]
        want, what = (dict, "a table") if isinstance(nxt, str) else (list, "an array")
        if child is None:
            raise ScenarioError(_SET, _key(here), _NOVALUE, f"{_key(here)}: not set, cannot set {_key(path)}")
        if not isinstance(child, want):
            problem = f"is not {what}, cannot set {_key(path)}"
            raise ScenarioError(_SET, _key(here), child, f"{_key(here)} = {_fmt(child)}: {problem}")
        node = child


def _entries(n: int) -> str:
    return f"{n} entr{'y' if n == 1 else 'ies'}"


_EXCLUSIVE = {("agents", "grid"): ("agents", "positions"), ("agents", "positions"): ("agents", "grid")}


def _apply_overrides(raw: dict[str, Any], overrides: Sequence[str], origins: dict[KeyPath, str]) -> None:
    """Apply ``--set`` strings to ``raw`` in order; record what each set."""
    if isinstance(overrides, str):
        overrides = (overrides,)
    for spec in overrides:
        if "=" not in spec:
            raise ScenarioError(_SET, None, _NOVALUE, f"{spec!r}: expected KEY=VALUE, e.g. agents.grid=3")
        key_text, value_text = (x.strip() for x in spec.split("=", 1))
        path = _parse_key(key_text, spec)
        value = _parse_value(key_text, value_text)
        _check_key(path, value)
        _assign(raw, path, value)
        other = _EXCLUSIVE.get(path[:2])
        if other is not None and isinstance(raw.get("agents"), dict):
            raw["agents"].pop(other[1], None)
        origins[path] = _SET


# --------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------


def _read_toml(path: "os.PathLike[str] | str", error: type[ScenarioError] = ScenarioError,
               what: str = "scenario file") -> dict[str, Any]:
    """Parse a TOML file; any failure is ``error`` naming the file (``what`` says which kind)."""
    file = os.fspath(path)
    try:
        with open(file, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise error(file, None, _NOVALUE, f"cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(file, None, _NOVALUE, f"not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(file, None, _NOVALUE, f"TOML syntax error: {exc}") from None


def load_scenario(
    path: "os.PathLike[str] | str", overrides: Sequence[str] = (), seed: Optional[int] = None
) -> Scenario:
    """Read, override and validate a scenario file.

    Args:
        path: the TOML scenario file.
        overrides: ``--set`` strings ``dotted.key=TOMLVALUE`` applied in order,
            each replacing one key (``agents.grid=3``, ``clock.mode=realtime``,
            ``plant.sources=[{position=[0.3,0.6], rate=20.0, decay=1.0}]``,
            ``plant.sources[0].rate=10``). Setting ``agents.grid`` removes
            ``agents.positions`` and vice versa.
        seed: if given, replaces the scenario's ``seed``.

    Raises:
        ScenarioError: naming the file (or ``--set`` / ``--seed``), the key
            and the value.
    """
    file = os.fspath(path)
    raw = _read_toml(file)
    origins: dict[KeyPath, str] = {}
    _apply_overrides(raw, overrides, origins)
    if seed is not None:
        raw["seed"] = seed
        origins[("seed",)] = "--seed"
    return _build(raw, file, origins)


def scenario_from_dict(raw: dict[str, Any], source: str) -> Scenario:
    """Validate a plain dict (TOML/JSON data) into a Scenario.

    ``source`` names where the data came from; it prefixes error messages.
    """
    return _build(raw, source, {})


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The fully resolved scenario (every key, defaults included) as JSON data.

    Arrays are lists; the unset one of agents.grid / agents.positions is
    omitted. ``scenario_from_dict(scenario_to_dict(s), ...) == s``.
    """
    return _drop_none(msgspec.json.decode(msgspec.json.encode(s)))


# --------------------------------------------------------------------------
# Key reference (for scenarios/README.md)
# --------------------------------------------------------------------------


def _type_name(t: mi.Type) -> str:
    """Short TOML type name of a bare type, for the key reference."""
    if isinstance(t, mi.VarTupleType):
        item = _unwrap(t.item_type)[0]
        return "array of tables" if isinstance(item, mi.StructType) else f"array of {_type_name(item)}"
    if isinstance(t, mi.TupleType):
        return "[x, y]"
    names = {mi.FloatType: "float", mi.IntType: "integer", mi.BoolType: "boolean",
             mi.StrType: "string", mi.LiteralType: "string"}
    return names.get(type(t), "value")


def _field_default(f: mi.Field) -> Any:
    """A field's default value, or NODEFAULT if it is required."""
    if f.default_factory is not msgspec.NODEFAULT:
        return f.default_factory()
    return f.default


def schema_rows(schema: mi.StructType = _SCHEMA) -> list[dict[str, str]]:
    """One row per key of ``schema`` (default: the scenario's): key, type, default,
    range, unit, meaning.

    Built from the Structs' msgspec metadata, so it cannot drift from the
    validator. Keys of array-of-table items are written ``plant.sources[].rate``.
    """
    rows: list[dict[str, str]] = []

    def add(t: mi.StructType, prefix: str) -> None:
        for f in t.fields:
            key = prefix + f.encode_name
            inner = _unwrap(_non_none(f.type)[0])[0]
            if isinstance(inner, mi.StructType):
                add(inner, key + ".")
                continue
            default = _field_default(f)
            rng = _bounds(inner)
            if isinstance(inner, mi.TupleType):
                rng = "each " + _bounds(_unwrap(inner.item_types[0])[0])
            elif isinstance(inner, mi.VarTupleType):
                item = _unwrap(inner.item_type)[0]
                if isinstance(item, mi.TupleType):
                    each = "each coordinate " + _bounds(_unwrap(item.item_types[0])[0])
                    rng = f"{rng}; {each}" if rng else each
            rows.append(
                {
                    "key": key,
                    "type": _type_name(inner),
                    "default": "required" if default is msgspec.NODEFAULT else (
                        "unset" if default is None else _fmt(default, limit=200)
                    ),
                    "range": rng,
                    "unit": _unit_of(f.type) or "",
                    "meaning": _unwrap(f.type)[1].get("description", ""),
                }
            )
            if isinstance(inner, mi.VarTupleType):
                item = _unwrap(inner.item_type)[0]
                if isinstance(item, mi.StructType):
                    add(item, key + "[].")

    add(schema, "")
    return rows


def schema_markdown(schema: mi.StructType = _SCHEMA) -> str:
    """The key reference of ``schema`` as a Markdown table (the scenario's is embedded in
    scenarios/README.md, the sweep file's in docs/reproduction.md)."""
    cols = ["key", "type", "default", "range", "unit", "meaning"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in schema_rows(schema):
        default = r["default"] if r["default"] in ("required", "unset") else f"`{r['default']}`"
        cells = [f"`{r['key']}`", r["type"], default, r["range"], r["unit"], r["meaning"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python -m diffmas.scenario: print the key reference
    print(schema_markdown(), end="")
