"""The sections of a scenario file: one frozen Struct per TOML table.

Each field's ``Meta`` (:func:`diffmas.scenario.config.typeinfo.meta`) carries its description,
bounds and unit: the validator's messages and the key reference are built from them.
Units: lengths in domain lengths (Omega = [0, 1]^2), times in simulated seconds unless
marked "wall", the field rho in its own concentration units. The root,
:class:`diffmas.scenario.root.Scenario`, and the rules across fields live in
:mod:`diffmas.scenario.root`.
"""

from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from diffmas.scenario.config.typeinfo import meta

_Coord = Annotated[float, Meta(ge=0, le=1, extra={"unit": "length"})]
"""One coordinate in the unit-square domain (domain lengths)."""

_Point = tuple[_Coord, _Coord]
"""A point (x, y) in Omega = [0, 1]^2 (domain lengths)."""


class Source(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A pollutant point source releasing ``rate * exp(-decay * t)``.

    Nodal-rate convention: the release is added directly to d(rho)/dt at the
    interior node nearest to ``position`` (rounding halves up).
    """

    position: Annotated[_Point, meta("source location [x, y]", "length")]
    rate: Annotated[float, meta("initial release rate (nodal rate, added to d(rho)/dt)", "rho/s", ge=0)]
    decay: Annotated[float, meta("exponential decay rate of the release", "1/s", ge=0)]


_DEFAULT_SOURCES = (Source(position=(0.75, 0.35), rate=20.0, decay=1.0),)


class ClockConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How simulated time advances."""

    mode: Annotated[
        Literal["lockstep", "realtime"],
        meta("lockstep: reproducible barrier per tick; realtime: plant follows the wall clock"),
    ] = "lockstep"
    rate: Annotated[float, meta("simulated seconds per wall second (realtime only)", "x wall clock", gt=0)] = 1.0
    barrier_timeout: Annotated[
        float, meta("how long an agent may be late for a tick before it is dropped", "wall s", gt=0)
    ] = 10.0


class PlantConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The diffusion field d(rho)/dt = k lap(rho) + sources - sprays on [0, 1]^2."""

    diffusivity: Annotated[float, meta("diffusion coefficient k", "length^2/s", gt=0)] = 0.01
    boundary: Annotated[
        Literal["neumann", "dirichlet"], meta("neumann: zero flux; dirichlet: rho = 0 on the edge")
    ] = "neumann"
    intervals: Annotated[
        int, meta("grid intervals per side; h = 1/intervals, (intervals-1)^2 interior nodes", ge=2, le=2048)
    ] = 30
    dt: Annotated[float, meta("plant time step", "s", gt=0)] = 0.002
    integrator: Annotated[Literal["euler", "rk4"], meta("time integrator (explicit)")] = "rk4"
    sources: Annotated[tuple[Source, ...], meta("pollutant point sources ([[plant.sources]] tables)")] = (
        _DEFAULT_SOURCES
    )

    @property
    def h(self) -> float:
        """Grid spacing (domain lengths)."""
        return 1.0 / self.intervals


class SensorConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The static sensor mesh: one sensor per interior node."""

    clip_negative: Annotated[bool, meta("a sensor reads max(rho, 0)")] = True
    noise_std: Annotated[float, meta("std of additive Gaussian reading noise (seeded)", "rho", ge=0)] = 0.0


_ControllerName = Annotated[str, Meta(pattern=r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*$")]
"""A controller factory "MODULE:CALLABLE" (imported when a run is validated)."""


class AgentOverrideConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A per-robot override of the controller ([[agents.overrides]]; a robot in at most one)."""

    ids: Annotated[tuple[Annotated[int, Meta(ge=0)], ...], meta("the robots it applies to", min_length=1)]
    controller: Annotated[
        _ControllerName | None, meta("their controller \"MODULE:CALLABLE\" (unset: agents.controller)")
    ] = None
    controller_params: Annotated[
        dict[str, Any] | None, meta("the table handed to their controller's CALLABLE (unset: agents.controller_params)")
    ] = None


_Grid = Annotated[int, Meta(ge=1, le=40)]
_Positions = Annotated[tuple[_Point, ...], Meta(min_length=1)]


class AgentConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The actuator robots: layout, dynamics gains and control law settings.

    Exactly one of ``grid`` and ``positions`` must be set (checked by
    :class:`Scenario`).
    """

    grid: Annotated[_Grid | None, meta("n for an n x n grouping (robot id = a*n + b)")] = None
    positions: Annotated[_Positions | None, meta("explicit initial positions [[x, y], ...]", "length")] = None
    mobile: Annotated[bool, meta("robots move (false: static baseline, spray only)")] = True
    kp: Annotated[float, meta("position gain k_p in a = k_p (c - p) - k_v v", "1/s^2", ge=0)] = 3.0
    kv: Annotated[float, meta("velocity (damping) gain k_v", "1/s", ge=0)] = 1.0
    spray_gain: Annotated[float, meta("k_pr: spray rate = k_pr * mean reading in the cell", "1/s", ge=0)] = 320.0
    start_time: Annotated[float, meta("robots do nothing before this time", "s", ge=0)] = 0.4
    control_period: Annotated[float, meta("time between control updates (command held between)", "s", gt=0)] = 0.2
    cell: Annotated[
        Literal["discrete", "polygon"],
        meta("discrete: Voronoi cell over sensor nodes; polygon: exact clipped cell"),
    ] = "discrete"
    body_radius: Annotated[
        float, meta("robot disc radius: collisions with obstacles and other robots", "length", gt=0, le=0.2)
    ] = 0.015
    start_jitter: Annotated[
        float, meta("each start position moves by a uniform offset in [-j, j]^2 from the seed (clamped to [0, 1]^2)",
                  "length", ge=0, le=0.2)
    ] = 0.0
    controller: Annotated[
        _ControllerName | None,
        meta("the robots' controller \"MODULE:CALLABLE\", called as CALLABLE(params, info) (unset: the built-in "
             "CVT law; docs/controllers.md)"),
    ] = None
    controller_params: Annotated[
        dict[str, Any] | None, meta("the table handed to the controller's CALLABLE as a dict (unset: {})")
    ] = None
    overrides: Annotated[
        tuple[AgentOverrideConfig, ...] | None,
        meta("per-robot controllers ([[agents.overrides]] tables: ids, controller, controller_params)"),
    ] = None


_Prob = Annotated[float, Meta(ge=0, le=1)]
_AgentIndex = Annotated[int, Meta(ge=0)]
_Delay = Annotated[float, Meta(ge=0, extra={"unit": "s"})]


class LossConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A loss model of a simulated link (decisions are pure functions of the
    seed and the message identity, so a lossy run reproduces bit for bit)."""

    model: Annotated[
        Literal["none", "bernoulli", "gilbert-elliott"],
        meta("none; bernoulli: each message lost with probability p; gilbert-elliott: two-state bursty loss"),
    ] = "none"
    p: Annotated[float, meta("bernoulli: probability a message is lost", "probability", ge=0, le=1)] = 0.0
    p_gb: Annotated[
        float, meta("gilbert-elliott: P(good -> bad) per message of a link", "probability", ge=0, le=1)
    ] = 0.0
    p_bg: Annotated[
        float, meta("gilbert-elliott: P(bad -> good) per message (mean burst = 1/p_bg)", "probability", ge=0, le=1)
    ] = 1.0
    loss_good: Annotated[
        float, meta("gilbert-elliott: probability of loss in the good state", "probability", ge=0, le=1)
    ] = 0.0
    loss_bad: Annotated[
        float, meta("gilbert-elliott: probability of loss in the bad state", "probability", ge=0, le=1)
    ] = 1.0


class SensorLinkConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The sensor -> agent samples: applied by each receiving agent; a missing reading is
    replaced by the last reading of that sensor that arrived (0 before any)."""

    loss: LossConfig = msgspec.field(default_factory=LossConfig)
    latency: Annotated[float, meta("delay of every sample (arrives at the first tick after)", "s", ge=0)] = 0.0
    jitter: Annotated[float, meta("extra random delay, uniform in [0, jitter)", "s", ge=0)] = 0.0


class LinkOverrideConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A per-link override of the beacon channel ([[comm.links]]; later entries win)."""

    sender: Annotated[_AgentIndex | None, meta("beacons from this agent (unset: from any)")] = None
    receiver: Annotated[_AgentIndex | None, meta("beacons to this agent (unset: to any)")] = None
    loss: Annotated[LossConfig | None, meta("loss model on these links (unset: comm.loss)")] = None
    latency: Annotated[_Delay | None, meta("latency on these links (unset: comm.latency)", "s")] = None
    jitter: Annotated[_Delay | None, meta("jitter on these links (unset: comm.jitter)", "s")] = None


class CommConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How robots learn their neighbours' positions: the simulated radio (docs/model.md, Neighbours).

    The medium lives in the plant: every live robot's radio sends one beacon per tick
    (its odometry); the channel below decides who hears it, and when.
    """

    mode: Annotated[
        Literal["broadcast", "range"],
        meta("broadcast: every robot hears every beacon; range: only robots within comm.range, "
           "with incremental neighbour search"),
    ] = "broadcast"
    range: Annotated[float, meta("range mode: a beacon reaches robots within this distance", "length", gt=0)] = 0.5
    search_start: Annotated[float, meta("range mode: first neighbour-search radius", "length", gt=0)] = 0.1
    search_step: Annotated[
        float, meta("range mode: search radius increment until the cell is certified", "length", gt=0)
    ] = 0.05
    expiry: Annotated[float, meta("a neighbour not heard from for longer is forgotten", "s", gt=0)] = 1.0
    latency: Annotated[float, meta("beacon delay (arrives at the first tick after)", "s", ge=0)] = 0.0
    jitter: Annotated[float, meta("extra random beacon delay, uniform in [0, jitter)", "s", ge=0)] = 0.0
    loss: LossConfig = msgspec.field(default_factory=LossConfig)
    links: Annotated[
        tuple[LinkOverrideConfig, ...], meta("per-link overrides of loss/latency/jitter ([[comm.links]] tables)")
    ] = ()
    sensors: SensorLinkConfig = msgspec.field(default_factory=SensorLinkConfig)
    diagnostics: Annotated[bool, meta("publish diag/comm every tick (recorded in the MCAP)")] = True
    beacons: Annotated[
        Literal["plant", "keyed"],
        meta("how beacons travel: plant: inside each robot's state message from the plant's medium; "
           "keyed: robot to robot over Zenoh on spatial keys beacon/<cx>/<cy>/<id>, each robot "
           "subscribed to the cells within its range (the medium still decides who hears what)"),
    ] = "plant"
    beacon_cell: Annotated[
        float, meta("keyed: side of the spatial cells beacons are keyed by", "length", gt=0, le=1)
    ] = 0.05
    beacon_wait: Annotated[
        float, meta("keyed: wall time a robot waits for an expected beacon before acting without it", "wall s", gt=0)
    ] = 2.0


class KillConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Kill an agent's process (SIGKILL) once the plant reports time >= at."""

    agent: Annotated[_AgentIndex, meta("the agent to kill")]
    at: Annotated[float, meta("simulated time of the kill (a multiple of plant.dt)", "s", ge=0)]


class BlackoutConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """An agent's radio is off (sends and hears nothing, sensor samples included) in [start, end)."""

    agent: Annotated[_AgentIndex, meta("the agent whose radio goes dark")]
    start: Annotated[float, meta("start of the blackout", "s", ge=0)]
    end: Annotated[float, meta("end of the blackout (exclusive), > start", "s", gt=0)]


class FaultsConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Injected faults: agent crashes and radio blackouts."""

    kill: Annotated[tuple[KillConfig, ...], meta("agents to kill: [{agent = 3, at = 2.0}, ...]")] = ()
    blackout: Annotated[
        tuple[BlackoutConfig, ...], meta("radio blackouts: [{agent = 1, start = 1.0, end = 2.0}, ...]")
    ] = ()


_Vec = tuple[float, float]


class ObstacleConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """An obstacle ([[obstacles]]): a shape at ``position``, static or moving (docs/model.md, Obstacles).

    Static unless ``velocity`` (constant velocity from ``start``) or ``waypoints``
    (followed at ``speed`` from ``position``; ``loop`` returns to it) is set.  Positions
    may lie outside [0, 1]^2 (a vessel entering the area).
    """

    shape: Annotated[
        Literal["circle", "rectangle", "chamfered", "polygon"],
        meta("circle (radius); rectangle (size, angle); chamfered rectangle (size, chamfer, angle); "
           "polygon (vertices, angle)"),
    ]
    position: Annotated[_Vec, meta("reference point (centre) at the start [x, y]", "length")]
    radius: Annotated[float, meta("circle: radius", "length", ge=0)] = 0.0
    size: Annotated[tuple[Annotated[float, Meta(gt=0)], Annotated[float, Meta(gt=0)]] | None,
                    meta("rectangle/chamfered: [width, height] before rotation", "length")] = None
    chamfer: Annotated[float, meta("chamfered: leg of the 45-degree corner cut (< half the shorter side)",
                                 "length", ge=0)] = 0.0
    vertices: Annotated[tuple[_Vec, ...], meta("polygon: vertices [[x, y], ...] relative to position", "length")] = ()
    angle: Annotated[float, meta("heading: rotation about position, counter-clockwise", "deg")] = 0.0
    risk: Annotated[float, meta("risk coefficient n of the fractional danger map (static obstacles)", ge=0.1, le=10)] = 2.0
    velocity: Annotated[_Vec | None, meta("constant velocity [vx, vy] from start", "length/s")] = None
    waypoints: Annotated[tuple[_Vec, ...], meta("points visited after position, in order", "length")] = ()
    speed: Annotated[float, meta("waypoints: speed along the path", "length/s", ge=0)] = 0.0
    loop: Annotated[bool, meta("waypoints: after the last, return to position and repeat")] = False
    start: Annotated[float, meta("time the motion begins (waits at position before)", "s", ge=0)] = 0.0


class AvoidanceConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Obstacle avoidance in the robots' command law a = f - k_v v + F_rep (docs/model.md, Obstacles).

    Active only in a scenario with [[obstacles]] (without, the paper's law runs
    unchanged).  Moving obstacles and known neighbours: Ge & Cui dynamic field; static
    obstacles: the fractional danger map.
    """

    enabled: Annotated[bool, meta("false: robots ignore obstacles (collisions are still detected)")] = True
    a_max: Annotated[float, meta("robot's maximum acceleration (braking; commands are clipped to it)",
                               "length/s^2", gt=0)] = 4.0
    rho0: Annotated[float, meta("Ge & Cui influence range rho_0", "length", gt=0)] = 0.12
    eta: Annotated[float, meta("Ge & Cui gain eta (F = eta / rho^2)", "length^3/s^2", ge=0)] = 0.002
    r_min: Annotated[float, meta("danger map: U = 1 within r_min of a boundary", "grid spacings h", gt=0)] = 1.0
    r_max: Annotated[float, meta("danger map: U = 0 beyond r_max (> r_min)", "grid spacings h", gt=0)] = 20.0
    threshold: Annotated[float, meta("danger level at and above which a zone is forbidden", gt=0, le=1)] = 0.8
    danger_gain: Annotated[float, meta("repulsion F = -danger_gain * grad U", "length^2/s^2", ge=0)] = 0.3
    margin: Annotated[float, meta("extra distance a moved centroid target keeps from a forbidden zone",
                                "length", ge=0)] = 0.02
    keep_clear: Annotated[bool, meta("robots repel known neighbours (discs of agents.body_radius) too")] = True
    sensing_range: Annotated[float, meta("robots perceive obstacles whose boundary is this close", "length",
                                       gt=0)] = 0.3
    lookahead: Annotated[float, meta("seconds of a moving obstacle's path (at its velocity) kept free of "
                                   "centroid targets", "s", ge=0)] = 1.0
    twin: Annotated[bool, meta("also run the scenario without obstacles in-process, for the cost of avoiding")] = True


class RecorderConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The MCAP recorder."""

    enabled: Annotated[bool, meta("record the run to run.mcap")] = True
