"""The agent node: one robot's brain on the bus (docs/model.md, Actuators; docs/protocol.md).

Per control tick it receives one message, its :class:`diffmas.bus.messages.AgentTick`: the
sensor samples, its odometry and the beacons its radio heard at this tick (being sent
one means the robot owes a command for the tick).  It keeps
them as last-known neighbour positions with their age (forgetting those older than the
expiry), applies the sensor → agent channel to the samples (a missing reading is the
last one that arrived), hands what it knows to its controller (:mod:`diffmas.agents.controller`;
the built-in CVT law unless the scenario names another), passes the action through the
plant-side layers, and replies.  What it acts on is fixed by the messages' contents,
never by arrival order, so runs are reproducible.

Before the run it introduces itself (:meth:`AgentNode.announce`: a Hello with its
protocol version) and is ready once the plant's Welcome accepts it.  A controller that
fails (:class:`diffmas.agents.controller.ControllerFault`) is reported on ``agent/<id>/fault``
and the robot answers no more ticks; the plant then ends the run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from diffmas.agents.avoidance import Sensed
from diffmas.agents.beacon_link import BeaconLink
from diffmas.agents.control import ControlParams, CvtController
from diffmas.agents.controller import Controller, ControllerFault, Layers, Observation, act
from diffmas.agents.neighbours import Knowledge
from diffmas.agents.sampling import SampleChannel
from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import PROTOCOL_VERSION, AgentTick, Beacons, Command, Done, Fault, Hello, Welcome
from diffmas.bus.node import IDLE_WAKE, Node
from diffmas.bus.rejects import Rejects
from diffmas.bus.transport import Bus


@dataclass(frozen=True)
class _Pending:
    """A tick received and checked, waiting (keyed transport) for its beacons."""

    msg: AgentTick
    readings: np.ndarray
    """(M,) the tick's sensor readings, unpacked once."""
    heard: Beacons
    """What the plant's medium delivered (empty with the keyed transport)."""
    expect: tuple[np.ndarray, np.ndarray]
    """Keyed transport: (K,) senders and (K,) seqs of the beacons to take from Zenoh."""


HELLO_AGAIN = 1.0
"""Wall seconds after which an unanswered Hello is sent again."""


class AgentNode(Node):
    # The runner's members (diffmas.bus.node.Node), kept as attributes: set in __init__.
    welcomed: bool = False
    refused: str | None = None
    finished: bool = False
    poll_interval: float = IDLE_WAKE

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
        self.pending: _Pending | None = None
        """Keyed transport: the tick whose expected beacons are still in transit."""
        self.known = Knowledge()
        comm = params.comm
        self.samples = SampleChannel(comm.samples, agent, len(sensors_xy), comm.period) if comm.samples else None
        self.rejects = Rejects(keys, f"agent/{agent}")
        self.finished = False
        self.last_tick = -1
        self.link = (BeaconLink(bus, keys, agent, comm.keyed, start, self._retry, self.rejects)
                     if comm.keyed else None)
        self._wait_since: float | None = None
        # Without keyed beacons nothing here needs a timer: wake the main thread rarely.
        self.poll_interval = min(0.05, comm.keyed.wait / 4) if comm.keyed else IDLE_WAKE
        self._cmd_key = keys.cmd(agent)
        bus.subscribe(keys.agent_tick(agent), self._on_tick)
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

    def _on_tick(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(AgentTick, key, payload)
        if msg is None:
            return
        try:
            readings, heard, expect = msg.readings(), msg.heard(), msg.expected()
        except ValueError:
            self.rejects.count(key)
            return
        # A repeat of a tick already answered, another robot's, or readings of another mesh.
        if msg.tick <= self.last_tick or msg.agent != self.id or len(readings) != len(self.sensors_xy):
            self.rejects.count(key)
            return
        if self.link is not None:
            self.link.send(msg)  # at once: the neighbours wait for it
        self.pending = _Pending(msg, readings, heard, expect)
        self._advance()

    def _on_done(self, key: str, payload: bytes) -> None:
        # Only the plant's Done ends the agent: anything else on the key is counted.
        if self.rejects.decode(Done, key, payload) is None or self.finished:
            return
        self.rejects.publish(self.bus)
        self.finished = True

    def _retry(self) -> None:
        """A beacon arrived: the tick waiting for it may be complete now."""
        if self.pending is not None:
            self._advance()

    def reject(self, key: str) -> None:
        self.rejects.count(key)

    def poll(self, now: float) -> None:
        """Called with the wall time (s): say Hello again while unanswered; stop waiting
        for beacons that do not come."""
        if self._announced and not self.welcomed and self.refused is None:
            if self._hello_at is None:
                self._hello_at = now
            elif now - self._hello_at > HELLO_AGAIN:
                self.announce()
        if self.pending is None or self.link is None:
            self._wait_since = None
            return
        if self._wait_since is None:
            self._wait_since = now  # handlers have no clock: the wait starts at this poll
        elif now - self._wait_since > self.link.params.wait:
            self._wait_since = None
            self._advance(give_up=True)

    def _advance(self, give_up: bool = False) -> None:
        p = self.pending
        if p is None:
            return
        if self.link is not None and not give_up and not self.link.ready(*p.expect):
            return  # the named beacons are still in transit
        self.pending = None
        state, tick = p.msg, p.msg.tick
        self.last_tick = tick
        if self.faulted:
            return
        comm = self.params.comm
        now = state.t
        beacons = self.link.take(*p.expect) if self.link is not None else p.heard
        heard = self.known.take(beacons.agent, beacons.seq, beacons.t, beacons.position, self.id)
        self.known.expire(now, comm.expiry)
        ids, pos, stamps = self.known.snapshot()
        readings = p.readings
        samples = len(readings)
        if self.samples is not None:
            readings, samples = self.samples.receive(tick, now, readings)
        obstacles = tuple(Sensed(o.kind, np.asarray(o.center), o.radius,
                                 np.asarray(o.vertices, dtype=float).reshape(-1, 2), np.asarray(o.velocity), o.risk,
                                 o.moving) for o in state.obstacles) if state.obstacles else ()
        obs = Observation(now, tick, self.id, np.asarray(state.position), np.asarray(state.velocity), self.sensors_xy,
                          readings, ids, pos, stamps, obstacles)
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
        target = action.target if action.target is not None else state.position
        self.bus.publish(self._cmd_key, codec.encode(Command(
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
