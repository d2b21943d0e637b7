"""The agent node: one robot's brain on the bus (MODEL §3, DESIGN §4).

Per control tick: on the sensor samples (the tick, with the manifest of live
agents) and its own odometry it publishes its beacon; once it holds a beacon for
this tick from every other live agent it computes its cell and command and replies.
What it acts on is fixed by the manifest, never by arrival order, so runs are
reproducible.  It keeps the last known position of each neighbour with its tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bus import codec
from bus.keys import Keys
from bus.messages import Beacon, BodyState, Command, Done, Sensors
from bus.transport import Bus

from .control import ControlParams, decide


@dataclass
class Known:
    """Last known neighbour positions: id → (position, tick heard)."""

    where: dict[int, tuple[tuple[float, float], int]] = field(default_factory=dict)


@dataclass
class _TickInbox:
    sensors: Sensors | None = None
    state: BodyState | None = None
    beacons: dict[int, Beacon] = field(default_factory=dict)
    replied: bool = False
    beaconed: bool = False
    missing: set[int] | None = None
    """Live agents whose beacon for this tick has not arrived (set once the manifest is known)."""


class AgentNode:
    def __init__(
        self, bus: Bus, keys: Keys, agent: int, params: ControlParams, sensors_xy: np.ndarray,
    ) -> None:
        self.bus, self.keys, self.id, self.params = bus, keys, agent, params
        self.sensors_xy = sensors_xy
        self.inbox: dict[int, _TickInbox] = {}
        self.known = Known()
        self.seq = 0
        self.rejected = 0
        self.finished = False
        self.ticks_done = 0
        bus.subscribe(keys.sensors, self._on_sensors)
        bus.subscribe(keys.state(agent), self._on_state)
        bus.subscribe(keys.all_beacons, self._on_beacon)
        bus.subscribe(keys.done, self._on_done)

    def _box(self, tick: int) -> _TickInbox:
        box = self.inbox.get(tick)
        if box is None:
            box = self.inbox[tick] = _TickInbox()
        return box

    def _on_sensors(self, key: str, payload: bytes) -> None:
        try:
            msg = codec.decode(Sensors, payload)
        except codec.MessageError:
            self.rejected += 1
            return
        if len(msg.values) != len(self.sensors_xy):
            self.rejected += 1
            return
        self._box(msg.tick).sensors = msg
        self._advance(msg.tick)

    def _on_state(self, key: str, payload: bytes) -> None:
        try:
            msg = codec.decode(BodyState, payload)
        except codec.MessageError:
            self.rejected += 1
            return
        if msg.agent != self.id:
            self.rejected += 1
            return
        self._box(msg.tick).state = msg
        self._advance(msg.tick)

    def _on_beacon(self, key: str, payload: bytes) -> None:
        try:
            msg = codec.decode(Beacon, payload)
        except codec.MessageError:
            self.rejected += 1
            return
        if msg.agent == self.id or self.keys.agent_of(key) != msg.agent:
            if msg.agent != self.id:
                self.rejected += 1
            return
        box = self._box(msg.tick)
        box.beacons[msg.agent] = msg
        if box.missing is not None:
            box.missing.discard(msg.agent)
            if box.missing:
                return
        self._advance(msg.tick)

    def _on_done(self, key: str, payload: bytes) -> None:
        self.finished = True

    def _advance(self, tick: int) -> None:
        box = self.inbox[tick]
        if box.sensors is None or box.state is None or box.replied:
            return
        if self.id not in box.sensors.live:
            return
        if not box.beaconed:
            box.beaconed = True
            self.bus.publish(self.keys.beacon(self.id), codec.encode(Beacon(
                tick=tick, t=box.sensors.t, agent=self.id, seq=self.seq, position=box.state.position)))
            self.seq += 1
        if box.missing is None:
            box.missing = {a for a in box.sensors.live if a != self.id and a not in box.beacons}
        if box.missing:
            return
        others = [a for a in box.sensors.live if a != self.id]
        for a in others:
            self.known.where[a] = (box.beacons[a].position, tick)
        self._reply(tick, box, others)

    def _reply(self, tick: int, box: _TickInbox, heard: list[int]) -> None:
        assert box.sensors is not None and box.state is not None
        ids = np.array(sorted(self.known.where), dtype=np.int64)
        pos = np.array([self.known.where[a][0] for a in ids.tolist()], dtype=float).reshape(-1, 2)
        d = decide(self.params, self.sensors_xy, np.asarray(box.sensors.values), self.id,
                   np.asarray(box.state.position), np.asarray(box.state.velocity), ids, pos)
        box.replied = True
        self.bus.publish(self.keys.cmd(self.id), codec.encode(Command(
            tick=tick, agent=self.id, acceleration=d.acceleration, spray=d.spray, target=d.target,
            cell_size=d.cell_size, heard=len(heard), sent=1)))
        self.ticks_done += 1
        for old in [k for k in self.inbox if k <= tick]:
            del self.inbox[old]
