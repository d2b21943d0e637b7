"""The radio medium (pure): who hears whose beacon, tick by tick (docs/model.md, Channel models).

Like ARGoS's range-and-bearing medium, the medium is part of the simulated world: every
live robot whose radio is on transmits one beacon per control tick — "robot s is at p"
stamped with its odometry at the tick, sequence number = the tick index — and the
medium applies the channel model of :mod:`diffmas.world.radio_channel` to each directed link s → r.

The radio's counters, in these words everywhere (this module, the messages
:class:`diffmas.bus.messages.CommDiag` / :class:`diffmas.bus.messages.CommTotals`, the plant's ledger,
the recorder's report and ``metrics.json``):

- **transmitted**: a beacon put on the air, once, by its sender (one per live robot
  whose radio is on, per tick; not per receiver);
- **offered**: a copy of a transmitted beacon offered to one link s → r — the receiver
  r alive and, in range mode, within ``range`` (positions at the tick; broadcast:
  every other live robot).  One transmitted beacon is offered to up to N − 1 links;
- **delivered**: an offered copy that reached its receiver: not lost by the loss model,
  arrived ``delay_ticks`` later (latency + jitter, rounded up to the next tick), and its
  receiver alive with its radio on at arrival;
- **dropped**: an offered copy that did not: lost by the loss model, or its receiver
  dead or its radio off at arrival;
- **in flight**: an offered copy not yet arrived.

Invariant: offered = delivered + dropped + in flight.  Robots report what they
**heard** (the beacons the medium handed them, counted at the receiver; in the plant's
transport, what was delivered to them).  The same words name the sensor samples of
``metrics.json`` ``comm.samples``: offered = the readings each tick carried to each
live robot, delivered = those that reached it.

Per tick the medium returns, for each receiver, the beacons arriving at that tick (each
with its original sequence number and time, so its age is known), and the per-link
counts; it keeps per-link totals.  No clock, no I/O: the caller passes the tick, its
time and the positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffmas.world.radio_channel import ChannelConfig, LinkSet, blacked_out, delay_ticks


@dataclass(frozen=True)
class AirTick:
    """What the medium did at one tick."""

    tick: int
    receiver: np.ndarray
    """(A,) receivers of the beacons arriving at this tick, sorted by (receiver, sender, seq)."""
    sender: np.ndarray
    seq: np.ndarray
    transmitting: np.ndarray
    """(N,) bool: whose radio transmitted at this tick."""
    link_offered: np.ndarray
    """(L,) beacons offered on each link at this tick (link k: senders[k] → receivers[k])."""
    link_delivered: np.ndarray
    link_dropped: np.ndarray

    @property
    def transmitted(self) -> int:
        """Beacons transmitted (one per transmitting radio)."""
        return int(self.transmitting.sum())

    @property
    def offered(self) -> int:
        """Copies offered, over every link."""
        return int(self.link_offered.sum())

    @property
    def delivered(self) -> int:
        return int(self.link_delivered.sum())

    @property
    def dropped(self) -> int:
        return int(self.link_dropped.sum())

    def heard_by(self, receiver: int) -> tuple[np.ndarray, np.ndarray]:
        """(senders, seqs) of the beacons ``receiver`` hears at this tick."""
        lo, hi = np.searchsorted(self.receiver, [receiver, receiver + 1])
        return self.sender[lo:hi], self.seq[lo:hi]


@dataclass
class _InFlight:
    link: np.ndarray
    seq: int


@dataclass
class RadioTotals:
    """Running totals: ``offered``, ``delivered``, ``dropped`` per link, (L,) each (link k:
    ``senders[k]`` → ``receivers[k]``); ``transmitted`` per robot."""

    offered: np.ndarray
    delivered: np.ndarray
    dropped: np.ndarray
    transmitted: np.ndarray
    """(N,) beacons each robot's radio transmitted."""


class Radio:
    """The medium over ``n`` robots; ``step`` once per control tick, ticks increasing."""

    def __init__(self, cfg: ChannelConfig, n: int, period: float) -> None:
        self.cfg, self.n, self.period = cfg, n, period
        s, r = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        off = s != r
        self.senders, self.receivers = s[off], r[off]
        self.links = LinkSet(cfg, "beacon", self.senders, self.receivers)
        self._ideal_loss = self.links.lossless and self.links.instant
        self._flight: dict[int, list[_InFlight]] = {}
        self._stamps: dict[int, tuple[float, np.ndarray]] = {}
        L = len(self.senders)
        self.totals = RadioTotals(np.zeros(L, np.int64), np.zeros(L, np.int64), np.zeros(L, np.int64),
                                  np.zeros(n, np.int64))
        self.tick = -1
        self._ids = np.arange(n)
        self._by_receiver = np.lexsort((self.senders, self.receivers))
        """(L,) the links in (receiver, sender) order: how a tick's arrivals are handed out."""

    def link_index(self, sender: int, receiver: int) -> int:
        """Index of link sender → receiver in the per-link arrays."""
        return sender * (self.n - 1) + (receiver if receiver < sender else receiver - 1)

    def stamp(self, seq: int) -> tuple[float, np.ndarray]:
        """(t, (N, 2) positions) the beacons with sequence number ``seq`` carry."""
        return self._stamps[seq]

    def oldest_in_flight(self, default: int) -> int:
        """The smallest sequence number still in the air (``default`` if none): no beacon
        older than it will be delivered any more."""
        return min((f.seq for fl in self._flight.values() for f in fl), default=default)

    @property
    def in_flight(self) -> int:
        return sum(len(f.link) for fl in self._flight.values() for f in fl)

    def step(self, tick: int, t: float, positions: np.ndarray, live: np.ndarray | list[int] | tuple[int, ...]) -> AirTick:
        """The medium at ``tick`` (time ``t``), robots at ``positions`` (N, 2), ``live`` ids."""
        if tick <= self.tick:
            raise ValueError(f"tick {tick} after {self.tick}")
        self.tick = tick
        self._forget_stamps()  # before this tick's arrivals leave the air: callers read their stamps
        n, L = self.n, len(self.senders)
        pos = np.array(positions, dtype=float).reshape(n, 2)
        alive = np.zeros(n, dtype=bool)
        alive[np.asarray(live, dtype=np.int64)] = True
        radio_on = alive & ~blacked_out(self.cfg.blackouts, self._ids, t)
        s, r = self.senders, self.receivers
        offered = radio_on[s] & alive[r]
        if self.cfg.range is not None:
            d = pos[s] - pos[r]
            offered &= d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= self.cfg.range * self.cfg.range
        link_offered = offered.astype(np.int64)
        link_dropped = np.zeros(L, np.int64)
        link_delivered = np.zeros(L, np.int64)
        self._stamps[tick] = (t, pos)
        if self._ideal_loss:
            now = np.flatnonzero(offered)
        else:
            dec = self.links.decide(tick)
            lost = offered & dec.lost
            link_dropped += lost
            going = offered & ~dec.lost
            after = delay_ticks(dec.delay, self.period)
            now = np.flatnonzero(going & (after == 0))
            later = np.flatnonzero(going & (after > 0))
            if len(later):
                for a in np.unique(after[later]).tolist():
                    self._flight.setdefault(tick + a, []).append(_InFlight(later[after[later] == a], tick))
        arrivals = [(now, np.full(len(now), tick, np.int64))]
        for f in self._flight.pop(tick, []):
            arrivals.append((f.link, np.full(len(f.link), f.seq, np.int64)))
        link = np.concatenate([a[0] for a in arrivals])
        seq = np.concatenate([a[1] for a in arrivals])
        ok = radio_on[r[link]]
        if len(arrivals) == 1:
            # Only this tick's beacons: one per link, one seq — the (receiver, sender)
            # order of the links is fixed, so it is picked out rather than sorted.
            link_dropped[link[~ok]] += 1
            arrived = np.zeros(L, dtype=bool)
            arrived[link[ok]] = True
            link_delivered += arrived
            link = self._by_receiver[arrived[self._by_receiver]]
            seq = seq[:len(link)]
        else:
            np.add.at(link_dropped, link[~ok], 1)
            link, seq = link[ok], seq[ok]
            np.add.at(link_delivered, link, 1)
            order = np.lexsort((seq, s[link], r[link]))
            link, seq = link[order], seq[order]
        tot = self.totals
        tot.offered += link_offered
        tot.delivered += link_delivered
        tot.dropped += link_dropped
        tot.transmitted += radio_on
        return AirTick(tick=tick, receiver=r[link], sender=s[link], seq=seq, transmitting=radio_on,
                       link_offered=link_offered, link_delivered=link_delivered, link_dropped=link_dropped)

    def _forget_stamps(self) -> None:
        keep = {f.seq for fl in self._flight.values() for f in fl}
        for k in [k for k in self._stamps if k not in keep]:
            del self._stamps[k]


def link_summary(air: AirTick, senders: np.ndarray, receivers: np.ndarray) -> dict[str, list[int]]:
    """The links with any activity at this tick, column-wise: src, dst, offered, delivered, dropped."""
    active = np.flatnonzero(air.link_offered | air.link_delivered | air.link_dropped)
    return {"src": senders[active].tolist(), "dst": receivers[active].tolist(),
            "offered": air.link_offered[active].tolist(), "delivered": air.link_delivered[active].tolist(),
            "dropped": air.link_dropped[active].tolist()}
