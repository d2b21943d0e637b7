"""The agent node: one robot's brain on the bus (MODEL §3, DESIGN §4).

Per control tick it receives the tick (sensor samples, the manifest of live
agents, the beacons on the air) and its own odometry; it keeps the beacons it hears
as last-known neighbour positions (with the tick heard), computes its cell and
command, and replies.  What it acts on is fixed by the tick's contents, never by
arrival order, so runs are reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bus import codec
from bus.keys import Keys
from bus.messages import BodyState, Command, Tick
from bus.transport import Bus

from .control import ControlParams, decide


@dataclass
class Known:
    """Last known neighbour positions: id → (position, tick heard)."""

    where: dict[int, tuple[tuple[float, float], int]] = field(default_factory=dict)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(K,) ids in increasing order and their (K, 2) positions."""
        ids = sorted(self.where)
        pos = np.array([self.where[a][0] for a in ids], dtype=float).reshape(-1, 2)
        return np.array(ids, dtype=np.int64), pos


@dataclass
class _TickInbox:
    tick: Tick | None = None
    state: BodyState | None = None


class AgentNode:
    def __init__(self, bus: Bus, keys: Keys, agent: int, params: ControlParams, sensors_xy: np.ndarray) -> None:
        self.bus, self.keys, self.id, self.params = bus, keys, agent, params
        self.sensors_xy = sensors_xy
        self.inbox: dict[int, _TickInbox] = {}
        self.known = Known()
        self.rejected = 0
        self.finished = False
        self.last_tick = -1
        bus.subscribe(keys.tick, self._on_tick)
        bus.subscribe(keys.state(agent), self._on_state)
        bus.subscribe(keys.done, self._on_done)

    def _box(self, tick: int) -> _TickInbox | None:
        if tick <= self.last_tick:
            return None  # a repeat of a tick already answered
        box = self.inbox.get(tick)
        if box is None:
            box = self.inbox[tick] = _TickInbox()
        return box

    def _on_tick(self, key: str, payload: bytes) -> None:
        try:
            msg = codec.decode(Tick, payload)
        except codec.MessageError:
            self.rejected += 1
            return
        box = self._box(msg.tick)
        if box is None or len(msg.sensors) != len(self.sensors_xy):
            self.rejected += 1
            return
        box.tick = msg
        self._advance(msg.tick, box)

    def _on_state(self, key: str, payload: bytes) -> None:
        try:
            msg = codec.decode(BodyState, payload)
        except codec.MessageError:
            self.rejected += 1
            return
        box = self._box(msg.tick)
        if box is None or msg.agent != self.id:
            self.rejected += 1
            return
        box.state = msg
        self._advance(msg.tick, box)

    def _on_done(self, key: str, payload: bytes) -> None:
        self.finished = True

    def _advance(self, tick: int, box: _TickInbox) -> None:
        if box.tick is None or box.state is None:
            return
        del self.inbox[tick]
        self.last_tick = tick
        for old in [k for k in self.inbox if k < tick]:
            del self.inbox[old]
        if self.id not in box.tick.live:
            return
        heard = [b for b in box.tick.beacons if b.agent != self.id]
        for b in heard:
            self.known.where[b.agent] = (b.position, tick)
        ids, pos = self.known.arrays()
        d = decide(self.params, self.sensors_xy, np.asarray(box.tick.sensors), self.id,
                   np.asarray(box.state.position), np.asarray(box.state.velocity), ids, pos)
        self.bus.publish(self.keys.cmd(self.id), codec.encode(Command(
            tick=tick, agent=self.id, acceleration=d.acceleration, spray=d.spray, target=d.target,
            cell_size=d.cell_size, heard=len(heard))))
