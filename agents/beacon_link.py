"""A robot's radio over Zenoh: the keyed beacon transport (``comm.beacons = "keyed"``).

Each robot publishes its beacon under the key of the spatial cell it is in
(``beacon/<cx>/<cy>/<id>``, :mod:`diffmas.bus.spatial`) and subscribes, with one wildcard
subscription per cell (``beacon/<cx>/<cy>/*``), to the cells that meet the disc it can
hear from: Zenoh then delivers to it the beacons of its neighbourhood, not the swarm's.

The medium of the plant (:mod:`diffmas.plant.radio`) still decides who hears what — range,
loss, latency, blackouts — so a keyed run is the same run as one over the plant's
medium, bit for bit: the robot's AgentTick names the beacons (sender, sequence
number) it hears at the tick, and the robot takes them from what Zenoh delivered,
waiting for the ones still in transit.

Why the subscriptions are always in place in time: they are updated once per tick,
just before the robot sends its command, to cover the disc of radius ``reach +
margin`` around where it is; the margin is at least twice the farthest it can move
in one control period under the command it is about to send (|v| T + ½ |a| T², the
held acceleration being constant over the period), and they are renewed whenever the
robot could leave that margin in the next period.  A sender's beacon for tick k
leaves only after the plant has all commands of tick k−1, so the receiver's
subscriptions for tick k were declared on the same link before its command: the router
knows them before it can route the beacon.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from diffmas.bus import codec
from diffmas.bus.keys import Keys, is_id
from diffmas.bus.messages import AgentTick, Beacon, Beacons
from diffmas.bus.rejects import Rejects
from diffmas.bus.spatial import Cell, CellGrid
from diffmas.bus.transport import Bus


@dataclass(frozen=True)
class KeyedParams:
    """Settings of the keyed transport (lengths in domain units, times in s)."""

    cell: float
    """Side of the spatial cells."""
    reach: float | None
    """Radius the robot hears from (comm.range); None: broadcast — every cell."""
    margin: float
    """Least slack of the subscribed disc beyond ``reach``."""
    wait: float
    """Wall seconds to wait for an expected beacon before acting without it."""


class BeaconLink:
    """One robot's side of the keyed transport over a :class:`diffmas.bus.transport.Bus`.

    ``on_arrival`` is called after each beacon is buffered (the node retries the
    tick it is waiting on).  Counters: ``received`` (beacons Zenoh delivered from
    others), ``rejected`` (undecodable payloads), ``missing`` (expected, never came).
    """

    def __init__(self, bus: Bus, keys: Keys, agent: int, params: KeyedParams,
                 start: tuple[float, float], on_arrival: Callable[[], None], rejects: Rejects | None = None) -> None:
        """``rejects``: the node's counter of refused payloads (undecodable beacons go there too)."""
        self.bus, self.keys, self.agent, self.params = bus, keys, agent, params
        self.rejects = rejects
        self.grid = CellGrid(params.cell)
        self.on_arrival = on_arrival
        self.buffer: dict[tuple[int, int], Beacon] = {}
        self.received = 0
        self.rejected = 0
        self.missing = 0
        self.gone: set[int] = set()
        """Robots whose process is gone: their beacons are no longer waited for."""
        self.cells: frozenset[Cell] = frozenset()
        self._centre = start
        self._slack = params.margin
        bus.watch_tokens(keys.agents_ready, self._on_token)
        if params.reach is None:
            bus.subscribe(keys.all_beacons, self._on_beacon)
        else:
            self._subscribe(start, params.margin)

    # --- sending ---------------------------------------------------------------------
    def send(self, state: AgentTick) -> None:
        """Publish this robot's beacon for ``state``'s tick (its odometry), if its radio is on."""
        if not state.transmit:
            return
        x, y = state.position
        self.bus.publish(self.keys.beacon(self.grid.cell_of(x, y), self.agent), codec.encode(Beacon(
            agent=self.agent, seq=state.tick, t=state.t, position=state.position)), state.t)

    # --- receiving -------------------------------------------------------------------
    def _on_beacon(self, key: str, payload: bytes) -> None:
        try:
            b = codec.decode(Beacon, payload)
        except codec.MessageError:
            self.rejected += 1
            if self.rejects is not None:
                self.rejects.count(key)
            return
        if b.agent == self.agent:
            return  # our own, looped back by a subscription to our cell
        self.received += 1
        self.buffer[(b.agent, b.seq)] = b
        self.on_arrival()

    def _on_token(self, key: str, alive: bool) -> None:
        # A crashed robot sends nothing more: the medium may still name the beacon it
        # would have sent at the tick it died in, so stop waiting for it.
        parsed = self.keys.parse_token(key)
        if not alive and parsed is not None and parsed[1] == "agent" and is_id(parsed[2]):
            self.gone.add(int(parsed[2]))
            self.on_arrival()

    def ready(self, senders: np.ndarray, seqs: np.ndarray) -> bool:
        """Whether every beacon (senders[k], seqs[k]) has arrived or will never come."""
        buf, gone = self.buffer, self.gone
        return all((s, q) in buf or s in gone for s, q in zip(senders.tolist(), seqs.tolist()))

    def take(self, senders: np.ndarray, seqs: np.ndarray) -> Beacons:
        """The beacons named, in that order, removed from the buffer, column-wise; those
        that have not arrived are left out and counted as ``missing`` (unless their
        sender is gone)."""
        out = []
        for s, q in zip(senders.tolist(), seqs.tolist()):
            b = self.buffer.pop((s, q), None)
            if b is not None:
                out.append(b)
            elif s not in self.gone:
                self.missing += 1
        return Beacons(np.array([b.agent for b in out], dtype=np.int64), np.array([b.seq for b in out], dtype=np.int64),
                       np.array([b.t for b in out], dtype=float),
                       np.array([b.position for b in out], dtype=float).reshape(-1, 2))

    def forget_before(self, seq: int) -> None:
        """Drop buffered beacons older than ``seq`` (the medium will never name them)."""
        for k in [k for k in self.buffer if k[1] < seq]:
            del self.buffer[k]

    # --- following the robot ---------------------------------------------------------
    def follow(self, position: tuple[float, float], velocity: tuple[float, float],
               acceleration: tuple[float, float], period: float) -> None:
        """Renew the subscriptions if the robot could leave their margin within the next
        ``period`` s, under the acceleration it is about to hold (units/s²)."""
        if self.params.reach is None:
            return
        step = math.hypot(*velocity) * period + 0.5 * math.hypot(*acceleration) * period * period
        step *= 1.0 + 1e-9  # the bound must hold in floating point too
        if math.dist(position, self._centre) + step <= self._slack:
            return
        self._subscribe(position, max(self.params.margin, 2.0 * step))

    def _subscribe(self, centre: tuple[float, float], slack: float) -> None:
        assert self.params.reach is not None
        want = self.grid.cells_within(centre[0], centre[1], self.params.reach + slack)
        for cell in sorted(want - self.cells):
            self.bus.subscribe(self.keys.beacon_cell(cell), self._on_beacon)
        for cell in sorted(self.cells - want):
            self.bus.unsubscribe(self.keys.beacon_cell(cell), self._on_beacon)
        self.cells, self._centre, self._slack = want, centre, slack
