"""The message types of the bus, each defined once.

Every type is a frozen msgspec Struct: the same definition validates a payload,
encodes it for the wire and for MCAP (JSON), and yields its JSON Schema
(:func:`bus.codec.json_schema`).  Units: positions in domain units (Ω = [0, 1]²),
velocities in units/s, accelerations in units/s², times in simulated seconds,
concentrations in ρ units, spray rates in ρ units per second (nodal rate).
"""

from __future__ import annotations

from typing import Annotated

import msgspec
from msgspec import Meta

TickIndex = Annotated[int, Meta(ge=0, description="control tick index")]
AgentId = Annotated[int, Meta(ge=0, le=1_000_000, description="robot id")]
SimTime = Annotated[float, Meta(ge=0.0, description="simulated time, s")]
Vec2 = tuple[float, float]
"""A 2-vector (x, y); JSON cannot carry NaN/Inf, so every decoded float is finite."""


class Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base of every bus message."""


class Start(Message):
    """Launcher → plant: all processes are ready; begin the run.

    ``expect`` names the nodes ("agent/3", "recorder/0") whose ``ready`` token the
    plant must itself observe before publishing tick 0 (so its session knows every
    subscriber).
    """

    expect: tuple[str, ...]
    wall_time: float


class Beacon(Message):
    """A robot's radio beacon: "robot ``agent`` is at ``position``" (seq-th beacon).

    Beacons travel inside the tick (see :class:`Tick`): every robot's radio sends one
    per tick, stamped with its odometry at the tick; each receiver applies the channel
    model to decide which of them it hears.
    """

    agent: AgentId
    seq: Annotated[int, Meta(ge=0)]
    position: Vec2


class Tick(Message):
    """Plant → agents: one control tick: the sensor mesh and the radio medium.

    ``sensors`` is the (m, m) mesh flattened in C order, m = intervals − 1; entry
    ``i * m + j`` is the sensor at ((i+1) h, (j+1) h).  ``live`` is the manifest of
    agents that take part in this tick (each owes a command).  ``beacons`` are the
    beacons on the air this tick, one per live robot.  Carrying them in the tick keeps
    an agent to one wake-up per tick instead of one per neighbour (measured: an
    all-to-all exchange cost ~10x the CPU of the barrier itself at N = 16).
    """

    tick: TickIndex
    t: SimTime
    live: tuple[AgentId, ...]
    sensors: tuple[float, ...]
    beacons: tuple[Beacon, ...]


class BodyState(Message):
    """Plant → agent: the robot's own odometry (ground truth) at a tick."""

    tick: TickIndex
    t: SimTime
    agent: AgentId
    position: Vec2
    velocity: Vec2


class Command(Message):
    """Agent → plant: the command held from this tick until the next.

    ``acceleration`` (units/s²) and ``spray`` (ρ/s, ≥ 0) are applied by the plant
    under zero-order hold.  ``target`` is the centroid the robot steers to,
    ``cell_size`` the number of sensors in its cell, ``heard`` the number of
    neighbour beacons it heard this tick.
    """

    tick: TickIndex
    agent: AgentId
    acceleration: Vec2
    spray: Annotated[float, Meta(ge=0.0)]
    target: Vec2
    cell_size: Annotated[int, Meta(ge=0)]
    heard: Annotated[int, Meta(ge=0)]


class Status(Message):
    """Plant → launcher/recorder: what happened since the previous status.

    ``t`` and ``P`` are every plant step in (t_prev, t_now] (P = plain sum of the
    readings).  ``positions`` is one (N, 2) list per entry of ``traj_t``.
    """

    tick: TickIndex
    t: tuple[float, ...]
    P: tuple[float, ...]
    traj_t: tuple[float, ...]
    positions: tuple[tuple[Vec2, ...], ...]
    sprayed: float
    overdose: float
    sent: Annotated[int, Meta(ge=0)] = 0
    heard: Annotated[int, Meta(ge=0)] = 0


class Done(Message):
    """Plant → everyone: the run has ended.  ``dropped`` maps agent → tick dropped."""

    t: SimTime
    ticks: Annotated[int, Meta(ge=0)]
    dropped: dict[str, int]
    rejected: Annotated[int, Meta(ge=0)]
    sent: Annotated[int, Meta(ge=0)] = 0
    heard: Annotated[int, Meta(ge=0)] = 0
    owed: Annotated[int, Meta(ge=0)] = 0
    """Beacon deliveries the manifests called for (sender × other live receivers)."""
    samples: Annotated[int, Meta(ge=0)] = 0
    """P(t) samples the plant published in its status messages (delivery across two
    keys is not ordered, so a collector waits until it holds them all)."""
    late_ticks: Annotated[int, Meta(ge=0)] = 0
    """Realtime: ticks the plant published more than a control period behind the wall clock."""
    late_commands: Annotated[int, Meta(ge=0)] = 0
    """Realtime: commands that arrived after the next tick had begun."""
    reason: str = "complete"


class Shutdown(Message):
    """Launcher → every node: results are in; exit now."""

    reason: str = "done"


ALL_TYPES: tuple[type[Message], ...] = (Start, Tick, BodyState, Beacon, Command, Status, Done, Shutdown)
