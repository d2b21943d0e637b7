"""The message types of the bus, each defined once.

Every type is a frozen msgspec Struct: the same definition validates a payload,
encodes it for the wire and for MCAP (JSON), and yields its JSON Schema
(:func:`diffmas.bus.codec.json_schema`).  Units: positions in domain units (Ω = [0, 1]²),
velocities in units/s, accelerations in units/s², times in simulated seconds,
concentrations in ρ units, spray rates in ρ units per second (nodal rate).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

import msgspec
import numpy as np
from msgspec import Meta

TickIndex = Annotated[int, Meta(ge=0, description="control tick index")]
MAX_AGENT = 1_000_000
"""The largest robot id."""
AgentId = Annotated[int, Meta(ge=0, le=MAX_AGENT, description="robot id")]
SimTime = Annotated[float, Meta(ge=0.0, description="simulated time, s")]
Count = Annotated[int, Meta(ge=0)]
Vec2 = tuple[float, float]
"""A 2-vector (x, y); JSON cannot carry NaN/Inf, so every decoded float is finite."""

Readings = Annotated[bytes, Meta(description=(
    "readings, float64 little-endian, C order (m*m*8 bytes: m*m the sensor count of the run's mesh); "
    "the receiver refuses a length that is not a multiple of 8 or a reading that is NaN or infinite "
    "(readings())"))]
"""The packed sensor readings of :attr:`Tick.sensors` and :attr:`AgentTick.sensors`."""


Scenario = Annotated[dict[str, Any], Meta(description=(
    "the resolved scenario: any JSON object; a number in it beyond float64's range (1e400) is refused"))]
"""A resolved scenario as :class:`RunSpec` and :class:`Welcome` carry it."""


PROTOCOL_VERSION = 2
"""The version of the agent ↔ plant protocol (``docs/protocol.md``): a plant refuses an
agent whose :class:`Hello` names another."""


class Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base of every bus message.

    Each subclass repeats ``frozen=True``: msgspec inherits it anyway, but a type checker
    reads the flag from each class's own header (and rejects a non-frozen subclass).
    """


class Start(Message, frozen=True):
    """Launcher → plant: all processes are ready; begin the run.

    ``expect`` names the nodes ("agent/3", "recorder/0") whose ``ready`` token the
    plant must itself observe before publishing tick 0 (so its session knows every
    subscriber).
    """

    expect: tuple[str, ...]
    wall_time: float


class Beacon(Message, frozen=True):
    """A robot's radio beacon: "robot ``agent`` was at ``position`` at time ``t``".

    Every live robot's radio sends one per tick (``seq`` = the tick index), stamped
    with its odometry at the tick.  The radio medium lives in the plant
    (:mod:`diffmas.plant.radio`): it applies the channel model and hands each robot the beacons
    that reach it, packed column-wise, inside that robot's own :class:`AgentTick`; a late
    beacon keeps its original ``seq`` and ``t``, so its age is known.  This struct is what
    one robot publishes with the keyed transport (``beacon/<cx>/<cy>/<id>``).
    """

    agent: AgentId
    seq: Annotated[int, Meta(ge=0)]
    t: SimTime
    position: Vec2


class Tick(Message, frozen=True):
    """Plant → observers (recorder, views, launcher): one control tick: the sensor mesh
    and the manifest.  Each live agent gets the same readings inside its own
    :class:`AgentTick`.

    ``sensors`` is the (m, m) mesh flattened in C order, m = intervals − 1; entry
    ``i * m + j`` is the sensor at ((i+1) h, (j+1) h).  It travels as packed float64
    (little-endian, 8 bytes a reading; base64 in JSON, ``contentEncoding: base64`` in
    the schema): every agent decodes them every tick, and the packed form decodes several
    times faster than JSON numbers, with the same bits (docs/performance.md has the
    figures).  :func:`pack_readings` and :meth:`readings` convert.  ``live`` is the
    manifest of agents that take part in this tick (each owes a command).  Sensor →
    agent loss is applied by each receiving agent (:mod:`diffmas.agents.sampling`).
    """

    tick: TickIndex
    t: SimTime
    live: tuple[AgentId, ...]
    sensors: Readings

    def readings(self) -> np.ndarray:
        """(m*m,) float64, read-only; ValueError unless whole, finite readings."""
        return unpack_readings(self.sensors)


READING = np.dtype("<f8")
"""How one sensor reading is packed in :attr:`Tick.sensors`."""


def pack_readings(values: np.ndarray) -> bytes:
    """(M,) readings → the bytes of :attr:`Tick.sensors`."""
    return np.ascontiguousarray(values, dtype=READING).tobytes()


def unpack_readings(data: bytes) -> np.ndarray:
    """The bytes of :attr:`Tick.sensors` → (M,) float64 (read-only view).

    JSON numbers cannot be NaN or infinite; packed bytes can, so they are checked here:
    a payload that is not whole readings or not finite raises ValueError."""
    if len(data) % READING.itemsize:
        raise ValueError(f"sensors: {len(data)} bytes is not a whole number of {READING.itemsize}-byte readings")
    values = np.frombuffer(data, dtype=READING)
    if not np.logical_and.reduce(np.isfinite(values)):
        raise ValueError("sensors: a reading is NaN or infinite")
    return values


class ObstacleState(Message, frozen=True):
    """One obstacle at a tick, as the world (ground truth) has it.

    ``kind`` "circle": ``center`` and ``radius``; "polygon": the world-frame
    ``vertices`` (rectangles, chamfered and rotated ones included; ``center`` is the
    reference point).  ``velocity`` in lengths/s; ``risk`` the danger map's risk
    coefficient n; ``moving``: handled by the Ge & Cui dynamic field, else by the
    fractional danger map (docs/model.md, Obstacles).
    """

    id: Annotated[int, Meta(ge=0)]
    kind: Literal["circle", "polygon"]
    center: Vec2
    velocity: Vec2 = (0.0, 0.0)
    radius: Annotated[float, Meta(ge=0.0)] = 0.0
    vertices: tuple[Vec2, ...] = ()
    angle: float = 0.0
    risk: Annotated[float, Meta(ge=0.0)] = 2.0
    moving: bool = False


class ObstacleFrame(Message, frozen=True):
    """Plant → recorder/launcher (``plant/obstacles``), once per control tick: every
    obstacle's state at the tick, and the ground-truth safety of the plant steps since
    the previous frame (see :class:`diffmas.plant.obstacles.SafetyStats`; None: nothing to
    measure, e.g. no obstacle).  ``unavoidable``: Ge & Cui unavoidable-collision brakes
    the agents reported in their commands of the previous tick."""

    tick: TickIndex
    t: SimTime
    obstacles: tuple[ObstacleState, ...]
    collisions: Count = 0
    robot_collisions: Count = 0
    min_clearance: float | None = None
    min_robot_distance: float | None = None
    forbidden_time: Annotated[float, Meta(ge=0.0)] = 0.0
    contact_time: Annotated[float, Meta(ge=0.0)] = 0.0
    unavoidable: Count = 0


SENDER = np.dtype("<u4")
"""How a robot id or a sequence number is packed in an :class:`AgentTick` column."""
STAMP = READING
"""How a beacon's stamp (s) or a coordinate is packed in an :class:`AgentTick` column."""


@dataclass(frozen=True)
class Beacons:
    """K beacons, column-wise (what :class:`AgentTick` carries; read-only arrays).

    ``agent`` (K,) senders, ``seq`` (K,) their sequence numbers (the ticks they were sent
    at), ``t`` (K,) their stamps (s), ``position`` (K, 2) where each sender was then."""

    agent: np.ndarray
    seq: np.ndarray
    t: np.ndarray
    position: np.ndarray

    def __len__(self) -> int:
        return len(self.agent)


def _column(data: bytes, dtype: np.dtype, per: int, name: str) -> np.ndarray:
    """The bytes of one packed column → (K,) or (K, per) values; ValueError unless whole."""
    size = dtype.itemsize * per
    if len(data) % size:
        raise ValueError(f"{name}: {len(data)} bytes is not a whole number of {size}-byte entries")
    values = np.frombuffer(data, dtype=dtype)
    return values.reshape(-1, per) if per > 1 else values


def _ids(data: bytes, name: str) -> np.ndarray:
    return _column(data, SENDER, 1, name)


def _agents(data: bytes, name: str) -> np.ndarray:
    values = _ids(data, name)
    if len(values) and int(values.max()) > MAX_AGENT:
        raise ValueError(f"{name}: robot id {int(values.max())} is over {MAX_AGENT}")
    return values


def _finite(data: bytes, per: int, name: str) -> np.ndarray:
    values = _column(data, STAMP, per, name)
    if not np.isfinite(values).all():
        raise ValueError(f"{name}: a value is NaN or infinite")
    return values


def _same_lengths(**columns: np.ndarray) -> None:
    sizes = {name: len(c) for name, c in columns.items()}
    if len(set(sizes.values())) > 1:
        raise ValueError("packed columns of different lengths: " + ", ".join(f"{k} {v}" for k, v in sizes.items()))


class AgentTick(Message, frozen=True):
    """Plant → one agent (``agent/<id>/tick``): everything the robot needs for a control
    tick, in one message — being sent one means being in the tick's manifest (the robot
    owes a command for it).

    ``position``, ``velocity``: its odometry at the tick (ground truth).  ``sensors``:
    the readings, packed as :attr:`Tick.sensors`.  ``heard_*``: the beacons its radio
    received at this tick (after the channel's loss and delay), column-wise and packed:
    senders and sequence numbers uint32, stamps (s) float64, positions float64 (K, 2) in
    C order, all little-endian, base64 in JSON; :meth:`heard` unpacks them.  The robot
    wakes once per tick whatever the number of its neighbours, and a beacon costs 32
    bytes and no Python object on either side (docs/architecture.md, The lockstep
    protocol).  ``obstacles``: what it perceives.
    """

    tick: TickIndex
    t: SimTime
    agent: AgentId
    position: Vec2
    velocity: Vec2
    sensors: Readings
    heard_from: Annotated[bytes, Meta(description=(
        "senders of the beacons heard, uint32 little-endian (K*4 bytes), each a robot id (<= 1000000); one K for "
        "the four heard_* columns, else the receiver refuses them all (heard())"))] = b""
    heard_seq: Annotated[bytes, Meta(description="their sequence numbers, uint32 little-endian (K*4 bytes)")] = b""
    heard_t: Annotated[bytes, Meta(description="their stamps (s), float64 little-endian (K*8 bytes), finite")] = b""
    heard_position: Annotated[bytes, Meta(
        description="their positions, float64 little-endian, (K, 2) in C order (K*16 bytes), finite")] = b""
    # The keyed transport (comm.beacons = "keyed"): robots publish their beacons over
    # Zenoh on spatial keys; the medium still decides who hears what, so ``heard_*`` stay
    # empty and these name the beacons to take from what Zenoh delivered.
    expect: Annotated[bytes, Meta(description=(
        "senders of the beacons to take, uint32 little-endian (K*4 bytes), each a robot id (<= 1000000); one K "
        "for expect and expect_seq, else the receiver refuses both (expected())"))] = b""
    """Senders of the beacons the medium delivers to this robot at this tick."""
    expect_seq: Annotated[bytes, Meta(description="their sequence numbers, uint32 little-endian (K*4 bytes)")] = b""
    """Their sequence numbers (the ticks they were sent at), entry by entry."""
    keep_from: Annotated[int, Meta(ge=0)] = 0
    """No beacon older than this sequence number will be expected again."""
    transmit: bool = True
    """Whether the robot's radio transmits at this tick (off during a blackout)."""
    obstacles: tuple[ObstacleState, ...] = ()
    """The obstacles the robot perceives at the tick (boundary within the sensing range)."""

    def readings(self) -> np.ndarray:
        """(m*m,) float64, read-only; ValueError unless whole, finite readings."""
        return unpack_readings(self.sensors)

    def heard(self) -> Beacons:
        """The beacons heard, unpacked (read-only views); ValueError unless every column
        is whole entries, the four have one length, the floats are finite and the
        senders robot ids (:func:`unpack_beacons`)."""
        return unpack_beacons(self.heard_from, self.heard_seq, self.heard_t, self.heard_position)

    def expected(self) -> tuple[np.ndarray, np.ndarray]:
        """Keyed transport: (K,) senders and (K,) sequence numbers of the beacons to take;
        ValueError unless whole entries of one length, the senders robot ids."""
        if not (self.expect or self.expect_seq):
            return NO_BEACONS.agent, NO_BEACONS.seq  # the plant's medium: nothing named
        senders, seqs = _agents(self.expect, "expect"), _ids(self.expect_seq, "expect_seq")
        _same_lengths(expect=senders, expect_seq=seqs)
        return senders, seqs


def _none(dtype: np.dtype, *shape: int) -> np.ndarray:
    """An empty read-only column."""
    values = np.zeros((0, *shape), dtype=dtype)
    values.flags.writeable = False
    return values


NO_BEACONS = Beacons(_none(SENDER), _none(SENDER), _none(STAMP), _none(STAMP, 2))
"""No beacon (shared: its columns are read-only)."""


def unpack_beacons(heard_from: bytes, heard_seq: bytes, heard_t: bytes, heard_position: bytes) -> Beacons:
    """:attr:`AgentTick.heard_from`, ``heard_seq``, ``heard_t``, ``heard_position`` →
    :class:`Beacons`; ValueError unless whole entries of one length, the floats finite,
    the senders robot ids (≤ :data:`MAX_AGENT`)."""
    k, rest = divmod(len(heard_from), SENDER.itemsize)
    if rest or len(heard_seq) != k * SENDER.itemsize or len(heard_t) != k * STAMP.itemsize \
            or len(heard_position) != 2 * k * STAMP.itemsize:
        # Not K whole entries in every column: the column-by-column checks say which.
        b = Beacons(_agents(heard_from, "heard_from"), _ids(heard_seq, "heard_seq"), _finite(heard_t, 1, "heard_t"),
                    _finite(heard_position, 2, "heard_position"))
        _same_lengths(heard_from=b.agent, heard_seq=b.seq, heard_t=b.t, heard_position=b.position)
        return b
    if not k:
        return NO_BEACONS
    # Every robot decodes one of these per tick: the fewest numpy calls that check it all.
    agent = np.frombuffer(heard_from, SENDER)
    if np.maximum.reduce(agent) > MAX_AGENT:
        raise ValueError(f"heard_from: robot id {int(agent.max())} is over {MAX_AGENT}")
    t, where = np.frombuffer(heard_t, STAMP), np.frombuffer(heard_position, STAMP)
    for name, values in (("heard_t", t), ("heard_position", where)):
        if not np.logical_and.reduce(np.isfinite(values)):
            raise ValueError(f"{name}: a value is NaN or infinite")
    return Beacons(agent, np.frombuffer(heard_seq, SENDER), t, where.reshape(k, 2))


def pack_ids(values: np.ndarray) -> bytes:
    """(K,) robot ids or sequence numbers → the bytes of an :class:`AgentTick` id column."""
    return np.ascontiguousarray(values, dtype=SENDER).tobytes()


def pack_floats(values: np.ndarray) -> bytes:
    """(K,) stamps or (K, 2) positions → the bytes of an :class:`AgentTick` float column."""
    return np.ascontiguousarray(values, dtype=STAMP).tobytes()


class Command(Message, frozen=True):
    """Agent → plant: the command held from this tick until the next.

    ``t`` is the simulated time of the tick it answers (the recorder's publish_time,
    like every message that has a simulated time).  ``acceleration`` (units/s²) and ``spray`` (ρ/s, ≥ 0) are applied by the plant
    under zero-order hold; with ``tick``, ``t`` and ``agent`` they are all a command must
    carry.  The rest is diagnostics (``diag/comm``, the Foxglove views), each with a
    default that is harmless when it is left out (no target, zeros, empty lists, no
    cell): ``target`` the centroid the robot steers to (``()``: not given),
    ``cell_size`` the number of sensors in its cell, ``heard`` the number of neighbour
    beacons it heard this tick; the neighbour-search ``radius`` and whether its cell was
    ``certified`` there; the neighbours it ``known``-s and the ``known_seq`` of the
    beacon each is known by; its believed discrete ``cell`` (``numpy.packbits`` of the
    (m²,) mask in the mesh's order; empty: not given); ``samples``, the sensor samples
    that reached it.
    """

    tick: TickIndex
    t: SimTime
    agent: AgentId
    acceleration: Vec2
    spray: Annotated[float, Meta(ge=0.0)]
    target: Annotated[tuple[float, ...], Meta(
        max_length=2, description="[x, y], the point steered to; [] (the default): not given (a one-number "
                                  "list carries nothing either)")] = ()
    cell_size: Annotated[int, Meta(ge=0)] = 0
    heard: Annotated[int, Meta(ge=0)] = 0
    known: tuple[AgentId, ...] = ()
    known_seq: Annotated[tuple[Annotated[int, Meta(ge=0)], ...], Meta(
        description="the seq each of known is known by, entry by entry: the plant reads the entries both lists "
                    "have (the shorter list's length)")] = ()
    radius: Annotated[float, Meta(ge=0.0, description="neighbour-search radius, domain lengths")] = 0.0
    certified: bool = True
    cell: Annotated[bytes, Meta(description=(
        "numpy.packbits of the believed (M,) cell mask, M the run's sensor count: ceil(M/8) bytes; "
        "\"\" (the default): not given; any other length is ignored"))] = b""
    samples: Annotated[int, Meta(ge=0)] = 0
    received: Annotated[int, Meta(ge=0)] = 0
    """Keyed transport: beacons Zenoh delivered to the robot since its previous command
    (everything from the cells it subscribes to, used or not)."""
    missing: Annotated[int, Meta(ge=0)] = 0
    """Keyed transport: expected beacons that had not arrived when it gave up waiting."""
    unavoidable: Annotated[int, Meta(ge=0)] = 0
    """Ge & Cui unavoidable-collision cases this tick (the robot brakes at a_max)."""


def view_of(cls: type[Message], *names: str) -> type[msgspec.Struct]:
    """A read-only view of message type ``cls`` for decoders that need only the fields
    ``names``: those fields exactly as ``cls`` declares them (types, constraints,
    defaults), the others skipped unvalidated (unknown fields are ignored).  Decoding a
    view skips the work of the fields it leaves out (e.g. base64 of a command's cell)."""
    fields = {f.name: f for f in msgspec.structs.fields(cls)}
    spec: list[tuple[str, Any] | tuple[str, Any, Any]] = []
    for name in names:
        f = fields[name]
        if f.required:
            spec.append((name, f.type))
        elif f.default_factory is msgspec.NODEFAULT:
            spec.append((name, f.type, f.default))
        else:
            spec.append((name, f.type, msgspec.field(default_factory=f.default_factory)))
    return msgspec.defstruct(f"{cls.__name__}View", spec, frozen=True, kw_only=True)


CommandView = view_of(Command, "tick", "agent", "spray", "target")
"""What the recorder's Foxglove views read of a :class:`Command` (they draw neither its
cell nor its neighbour lists, so decoding skips them)."""

AgentTickView = view_of(AgentTick, "tick", "agent", "position", "heard_from", "heard_seq", "heard_t", "heard_position")
"""What the Foxglove views read of an :class:`AgentTick`: the radio links (decoding skips
its readings, which the views take from the shared :class:`Tick`)."""


class Status(Message, frozen=True):
    """Plant → launcher/recorder: what happened since the previous status.

    ``t`` and ``P`` are every plant step in (t_prev, t_now] (P = plain sum of the
    readings).  ``positions`` is one (N, 2) list per entry of ``traj_t``.
    """

    tick: TickIndex
    t: tuple[float, ...]
    P: Annotated[tuple[float, ...], Meta(description="P at each entry of t (as many entries)")]
    traj_t: tuple[float, ...]
    positions: Annotated[tuple[tuple[Vec2, ...], ...], Meta(
        description="the (N, 2) body positions at each entry of traj_t (as many entries; N the robots)")]
    sprayed: float
    overdose: float
    transmitted: Annotated[int, Meta(ge=0)] = 0
    """Beacons transmitted at the latest tick (radio counters: :mod:`diffmas.plant.radio`)."""
    heard: Annotated[int, Meta(ge=0)] = 0
    """Beacons the robots reported hearing in the commands held since that tick began."""


class LinkCounts(Message, frozen=True):
    """Per-link counts, column-wise (link k: ``src[k]`` → ``dst[k]``; the five columns have
    one length); only active links.  The words (offered, delivered, dropped) are defined
    in :mod:`diffmas.plant.radio`."""

    src: tuple[AgentId, ...]
    dst: tuple[AgentId, ...]
    offered: tuple[Count, ...]
    """Beacons the medium offered on the link (the receiver alive and in range)."""
    delivered: tuple[Count, ...]
    dropped: tuple[Count, ...]


class AgentComm(Message, frozen=True):
    """One agent's communication state at a tick (from its command and the plant's truth)."""

    agent: AgentId
    heard: Count
    neighbours: tuple[AgentId, ...]
    ages: Annotated[tuple[Annotated[float, Meta(ge=0.0)], ...], Meta(
        description="age (s) of what the agent knows of each of neighbours (as many entries)")]
    radius: Annotated[float, Meta(ge=0.0)]
    certified: bool
    cell_error: Annotated[float, Meta(ge=0.0)]
    """Area of the symmetric difference between the agent's believed cell and its true
    Voronoi cell (sensor-mesh measure: differing sensors × h²), domain area."""
    samples: Count = 0


class CommDiag(Message, frozen=True):
    """Plant → recorder (``diag/comm``): what the radio did at one tick and what each agent knew.
    The counters' words are defined in :mod:`diffmas.plant.radio` (offered = delivered + dropped +
    in flight, over the links)."""

    tick: TickIndex
    t: SimTime
    transmitted: Count
    """Beacons transmitted (one per transmitting radio)."""
    offered: Count
    """Copies offered, over every link."""
    delivered: Count
    dropped: Count
    in_flight: Count
    links: LinkCounts
    agents: tuple[AgentComm, ...]
    covered: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0
    """Fraction of the sensors inside some live agent's believed cell (1: nothing unclaimed)."""


class CommTotals(Message, frozen=True):
    """The run's communication totals (in :class:`Done`); the radio counters' words are
    defined in :mod:`diffmas.plant.radio`.  Done carries no other copy of them."""

    transmitted: Count = 0
    offered: Count = 0
    delivered: Count = 0
    dropped: Count = 0
    in_flight: Count = 0
    transmitted_by: dict[str, Count] = {}
    """Agent → beacons its radio transmitted."""
    delivered_to: dict[str, Count] = {}
    """Agent → beacons the medium delivered to it."""
    heard: dict[str, Count] = {}
    """Agent → beacons it reported hearing (measured at the receiver)."""
    agent_ticks: Count = 0
    certified: Count = 0
    radius_sum: float = 0.0
    age_sum: float = 0.0
    age_count: Count = 0
    samples_offered: Count = 0
    """Sensor samples the ticks offered to live agents (mesh size × live agents, per tick)."""
    samples_delivered: Count = 0
    """Sensor samples that reached the agents (after each agent's sensor loss)."""
    cell_error_sum: float = 0.0
    cell_error_max: float = 0.0
    cell_error_count: Count = 0
    covered_final: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0
    """:attr:`CommDiag.covered` at the last tick."""
    received: dict[str, Count] = {}
    """Keyed transport: agent → beacons Zenoh delivered to it (used or not)."""
    missing: Count = 0
    """Keyed transport: expected beacons that never arrived in time."""


class Done(Message, frozen=True):
    """Plant → everyone: the run has ended.  ``dropped`` maps agent → tick dropped
    (``dropped_t``: the simulated time, ``dropped_why``: liveliness lost or barrier timeout).
    The radio's counters are in ``comm`` alone."""

    t: SimTime
    ticks: Annotated[int, Meta(ge=0)]
    dropped: Annotated[dict[str, int], Meta(description="robot id (decimal) → the tick it was dropped at")]
    rejected: Annotated[int, Meta(ge=0)]
    samples: Annotated[int, Meta(ge=0)] = 0
    """P(t) samples the plant published in its status messages (delivery across two
    keys is not ordered, so a collector waits until it holds them all)."""
    late_ticks: Annotated[int, Meta(ge=0)] = 0
    """Realtime: ticks the plant published more than a control period behind the wall clock."""
    late_commands: Annotated[int, Meta(ge=0)] = 0
    """Realtime: commands that arrived after the next tick had begun."""
    reason: str = "complete"
    dropped_t: dict[str, float] = {}
    dropped_why: dict[str, str] = {}
    comm: CommTotals | None = None
    obstacle_frames: Annotated[int, Meta(ge=0)] = 0
    """:class:`ObstacleFrame` messages the plant published (a collector waits for them all)."""


class Rejected(Message, frozen=True):
    """Any node → launcher/recorder (``diag/rejected``): the payloads it refused during
    the run — not decodable, wrong type, out of range, or not fitting (a command for
    another tick) — per key kind (``agent/*/cmd``)."""

    node: Annotated[str, Meta(max_length=64)]
    """"role/id" of the reporting node ("agent/3", "plant/0", "launcher/0")."""
    total: Count
    by_kind: dict[str, Count] = {}


class RunInfo(Message, frozen=True):
    """Launcher → recorder: the run is over; these are its launcher-side facts."""

    # On ``diag/run``, once the run's results are in: what only the launcher knows (its wall
    # times, the OS processes that hosted agents), so that the recording alone rebuilds
    # ``metrics.json``.  On it the recorder writes the ``diffmas.result`` metadata record and
    # finalises its file.  (The docstring is the schema's description: recordings carry it.)
    agent_processes: Annotated[int, Meta(ge=0)]
    wall: dict[str, float]
    """Wall seconds: ``startup``, ``sim`` and ``total`` (so far) of the launcher."""
    agent_pids: dict[str, int] = {}


class RunSpec(Message, frozen=True):
    """Plant → recorder (``plant/scenario``): the run the plant is running.

    ``scenario`` is the fully resolved scenario (every key, defaults filled in, as
    ``diffmas.scenario.root.scenario_to_dict`` writes it), ``seed`` its seed, and the
    plant host's facts: package ``versions``, ``host`` name, ``python`` version.
    Published when the run starts and again just before Done (``t``: the simulated
    time then), so a recorder started alone — even one that joins late — stores the
    scenario in its file's metadata like ``diffmas run`` does.
    """

    t: SimTime
    scenario: Scenario
    seed: int
    versions: dict[str, str] = {}
    host: str = ""
    python: str = ""


class Shutdown(Message, frozen=True):
    """Launcher → every node: results are in; exit now."""

    reason: str = "done"


class Hello(Message, frozen=True):
    """Agent → plant (``agent/<id>/hello``): "robot ``agent`` is here and speaks protocol
    ``protocol``".  Sent once the plant's ``alive`` token is seen, again if no
    :class:`Welcome` came within a second; the agent declares its ``ready`` token only
    once welcomed.  ``name``: free text naming the implementation (for the logs)."""

    agent: AgentId
    protocol: Annotated[int, Meta(ge=0)]
    name: Annotated[str, Meta(max_length=128)] = ""


class Welcome(Message, frozen=True):
    """Plant → agent (``agent/<id>/welcome``): the answer to a :class:`Hello`.

    ``protocol`` is the plant's version; ``accepted`` False names both versions in
    ``reason`` (the agent must not declare ``ready``; the plant never counts it ready).
    ``scenario`` is the run's resolved scenario (as in :class:`RunSpec`; empty when the
    plant was not given one): what an agent needs of it — gains, mesh, periods."""

    agent: AgentId
    protocol: Annotated[int, Meta(ge=0)]
    accepted: bool
    reason: str = ""
    scenario: Scenario = {}


class Fault(Message, frozen=True):
    """Agent → plant (``agent/<id>/fault``): the robot's controller failed at tick
    ``tick`` (simulated time ``t``); ``error`` says how.  The plant ends the run: its
    Done's ``reason`` is ``"fault: "`` + ``error``."""

    agent: AgentId
    tick: TickIndex
    t: SimTime
    error: Annotated[str, Meta(max_length=4000)]


class Notice(Message, frozen=True):
    """Plant → agent (``agent/<id>/notice``; the launcher and the recorder hear it too):
    what the plant did with robot ``agent`` at tick ``tick`` (simulated time ``t``) that
    the robot could not otherwise learn.

    ``kind`` ``"refused"``: a command of the robot's was refused (malformed, or not
    fitting the tick: its ``t`` is not the tick's, it answers another tick, ...); at most
    one such notice per robot per tick.  ``"dropped"``: the robot left the run (barrier
    timeout, lost liveliness, controller fault), once.  ``reason`` says why in words."""

    agent: AgentId
    tick: TickIndex
    t: SimTime
    kind: Literal["refused", "dropped"]
    reason: Annotated[str, Meta(max_length=4000)]


ALL_TYPES: tuple[type[Message], ...] = (Start, Tick, AgentTick, Beacon, Command, Status, Done, RunSpec, Shutdown,
                                        LinkCounts, AgentComm, CommDiag, CommTotals, Rejected, ObstacleState,
                                        ObstacleFrame, Hello, Welcome, Fault, Notice, RunInfo)
