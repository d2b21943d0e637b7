"""The agent node: one robot's brain on the bus (docs/model.md, Actuators; docs/protocol.md).

Per control tick it receives the tick (sensor samples, the manifest of live agents) and
its own body state, which carries the beacons its radio heard at this tick.  It keeps
them as last-known neighbour positions with their age (forgetting those older than the
expiry), applies the sensor → agent channel to the samples (a missing reading is the
last one that arrived), hands what it knows to its controller (:mod:`agents.controller`;
the built-in CVT law unless the scenario names another), passes the action through the
plant-side layers, and replies.  What it acts on is fixed by the messages' contents,
never by arrival order, so runs are reproducible.

Before the run it introduces itself (:meth:`AgentNode.announce`: a Hello with its
protocol version) and is ready once the plant's Welcome accepts it.  A controller that
fails (:class:`agents.controller.ControllerFault`) is reported on ``agent/<id>/fault``
and the robot answers no more ticks; the plant then ends the run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from bus import codec
from bus.keys import Keys
from bus.messages import PROTOCOL_VERSION, BodyState, Command, Done, Fault, Hello, Tick, Welcome
from bus.rejects import Rejects
from bus.runner import IDLE_WAKE
from bus.transport import Bus

from .avoidance import Sensed
from .beacon_link import BeaconLink
from .control import ControlParams, CvtController
from .controller import Controller, ControllerFault, Layers, Observation, act
from .neighbours import Knowledge
from .sampling import SampleChannel


@dataclass
class _TickInbox:
    tick: Tick | None = None
    readings: np.ndarray | None = None
    """(M,) the tick's sensor readings, unpacked once."""
    state: BodyState | None = None


HELLO_AGAIN = 1.0
"""Wall seconds after which an unanswered Hello is sent again."""


class AgentNode:
    def __init__(self, bus: Bus, keys: Keys, agent: int, params: ControlParams, sensors_xy: np.ndarray,
                 start: tuple[float, float] = (0.5, 0.5), controller: Controller | None = None) -> None:
        """``start``: the robot's initial position (where the keyed transport first listens);
        ``controller``: the robot's control law (None: the built-in :class:`CvtController`)."""
        self.bus, self.keys, self.id, self.params = bus, keys, agent, params
        self.controller: Controller = controller if controller is not None else CvtController(params)
        av = params.avoid if params.avoid is not None and params.avoid.enabled else None
        self.layers = Layers(mobile=params.mobile, avoid=av)
        self.welcomed = False
        """The plant accepted this robot's Hello (its ``ready`` token may go up)."""
        self.refused: str | None = None
        self.faulted = False
        self._hello_at: float | None = None
        self._announced = False
        self.sensors_xy = sensors_xy
        self.inbox: dict[int, _TickInbox] = {}
        self.known = Knowledge()
        comm = params.comm
        self.samples = SampleChannel(comm.samples, agent, len(sensors_xy), comm.period) if comm.samples else None
        self.rejects = Rejects(keys, f"agent/{agent}")
        self.finished = False
        self.last_tick = -1
        self.link = (BeaconLink(bus, keys, agent, comm.keyed, start, self._retry, self.rejects)
                     if comm.keyed else None)
        self._waiting: int | None = None
        """Keyed transport: the tick whose expected beacons are still in transit."""
        self._wait_since: float | None = None
        # Without keyed beacons nothing here needs a timer: wake the main thread rarely.
        self.poll_interval = min(0.05, comm.keyed.wait / 4) if comm.keyed else IDLE_WAKE
        bus.subscribe(keys.tick, self._on_tick)
        bus.subscribe(keys.state(agent), self._on_state)
        bus.subscribe(keys.done, self._on_done)
        bus.subscribe(keys.welcome(agent), self._on_welcome)

    def announce(self) -> None:
        """Say Hello to the plant (call once its ``alive`` token is seen)."""
        self._announced = True
        self._hello_at = None  # the next poll starts the wait for the Welcome
        self.bus.publish(self.keys.hello(self.id), codec.encode(Hello(agent=self.id, protocol=PROTOCOL_VERSION,
                                                                      name="diffmas")))

    def _on_welcome(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(Welcome, key, payload)
        if msg is None or msg.agent != self.id:
            if msg is not None:
                self.rejects.count(key)
            return
        if msg.accepted:
            self.welcomed = True
        elif not self.welcomed:
            self.refused = msg.reason
            print(f"diffmas agent {self.id}: refused by the plant: {msg.reason}", file=sys.stderr)
        wake = getattr(self.bus, "wake", None)
        if wake is not None:
            wake()

    def _box(self, tick: int) -> _TickInbox | None:
        if tick <= self.last_tick:
            return None  # a repeat of a tick already answered
        box = self.inbox.get(tick)
        if box is None:
            box = self.inbox[tick] = _TickInbox()
        return box

    def _on_tick(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(Tick, key, payload)
        if msg is None:
            return
        box = self._box(msg.tick)
        try:
            readings = msg.readings()
        except ValueError:
            readings = None
        if box is None or readings is None or len(readings) != len(self.sensors_xy):
            self.rejects.count(key)
            return
        box.tick, box.readings = msg, readings
        self._advance(msg.tick, box)

    def _on_state(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(BodyState, key, payload)
        if msg is None:
            return
        box = self._box(msg.tick)
        if box is None or msg.agent != self.id:
            self.rejects.count(key)
            return
        box.state = msg
        if self.link is not None:
            self.link.send(msg)  # at once: the neighbours wait for it
        self._advance(msg.tick, box)

    def _on_done(self, key: str, payload: bytes) -> None:
        # Only the plant's Done ends the agent: anything else on the key is counted.
        if self.rejects.decode(Done, key, payload) is None or self.finished:
            return
        self.rejects.publish(self.bus)
        self.finished = True

    def _retry(self) -> None:
        """A beacon arrived: the tick waiting for it may be complete now."""
        if self._waiting is not None:
            box = self.inbox.get(self._waiting)
            if box is not None:
                self._advance(self._waiting, box)

    def poll(self, now: float) -> None:
        """Called with the wall time (s): say Hello again while unanswered; stop waiting
        for beacons that do not come."""
        if self._announced and not self.welcomed and self.refused is None:
            if self._hello_at is None:
                self._hello_at = now
            elif now - self._hello_at > HELLO_AGAIN:
                self.announce()
        if self._waiting is None or self.link is None:
            self._wait_since = None
            return
        if self._wait_since is None:
            self._wait_since = now  # handlers have no clock: the wait starts at this poll
        elif now - self._wait_since > self.link.params.wait:
            tick, self._waiting, self._wait_since = self._waiting, None, None
            box = self.inbox.get(tick)
            if box is not None:
                self._advance(tick, box, give_up=True)

    def _advance(self, tick: int, box: _TickInbox, give_up: bool = False) -> None:
        if box.tick is None or box.readings is None or box.state is None:
            return
        state = box.state
        if self.link is not None and not give_up and not self.link.ready(state.expect, state.expect_seq):
            self._waiting = tick
            return
        self._waiting = None
        del self.inbox[tick]
        self.last_tick = tick
        for old in [k for k in self.inbox if k < tick]:
            del self.inbox[old]
        if self.id not in box.tick.live or self.faulted:
            return
        comm = self.params.comm
        now = box.state.t
        beacons = self.link.take(state.expect, state.expect_seq) if self.link is not None else box.state.heard
        others = [b for b in beacons if b.agent != self.id]
        heard = len(others)
        self.known.hear_many([b.agent for b in others], [b.seq for b in others], [b.t for b in others],
                             [b.position for b in others])
        self.known.expire(now, comm.expiry)
        ids, pos = self.known.arrays()
        readings = box.readings
        samples = len(readings)
        if self.samples is not None:
            readings, samples = self.samples.receive(tick, now, readings)
        obstacles = tuple(Sensed(o.kind, np.asarray(o.center), o.radius,
                                 np.asarray(o.vertices, dtype=float).reshape(-1, 2), np.asarray(o.velocity), o.risk,
                                 o.moving) for o in box.state.obstacles)
        position = np.asarray(box.state.position)
        obs = Observation(now, tick, self.id, position, np.asarray(box.state.velocity), self.sensors_xy, readings,
                          ids, pos, self.known.stamps(), obstacles)
        try:
            d = act(self.controller, obs, self.layers)
        except ControllerFault as exc:
            self._fault(tick, now, str(exc))
            return
        action = d.action
        known, known_seq = self.known.seqs()
        received = missing = 0
        if self.link is not None:
            link = self.link
            link.forget_before(state.keep_from)
            # Before the command leaves: the next tick's beacons must find the subscriptions.
            link.follow(state.position, state.velocity, d.accel, comm.period)
            received, missing = link.received, link.missing
            link.received = link.missing = 0
        target = action.target if action.target is not None else box.state.position
        self.bus.publish(self.keys.cmd(self.id), codec.encode(Command(
            tick=tick, t=now, agent=self.id, acceleration=d.accel, spray=d.spray,
            target=(float(target[0]), float(target[1])), cell_size=int(action.cell_size), heard=heard,
            radius=float(action.radius), certified=bool(action.certified), known=known, known_seq=known_seq,
            cell=np.packbits(action.cell).tobytes() if action.cell is not None else b"",
            samples=samples, received=received, missing=missing, unavoidable=d.unavoidable)), now)

    def _fault(self, tick: int, t: float, error: str) -> None:
        """The controller failed: tell the plant (which ends the run), answer no more."""
        self.faulted = True
        print(f"diffmas agent {self.id}: {error}", file=sys.stderr)
        self.bus.publish(self.keys.fault(self.id), codec.encode(Fault(agent=self.id, tick=tick, t=t,
                                                                      error=error[:4000])), t)
