"""What the plant counts over a run, and the messages made of it (pure: no bus, no clock).

:class:`Ledger` keeps every figure that ends up in ``diag/comm`` (:class:`CommDiag`,
one per tick), in the status messages (the tick's transmitted and heard beacons) and
in :class:`Done` (the radio's totals in :class:`CommTotals`, the robots dropped, the
samples and obstacle frames published, what was late in realtime).  The node hands it
each tick's radio step and each command; it builds the messages, the node publishes them.
The radio counters' words (transmitted, offered, delivered, dropped) are defined in
:mod:`diffmas.plant.radio`.

A tick is accounted once, after it is over (:meth:`Ledger.close`): in lockstep the
plant sends tick k+1 first and accounts tick k while the agents compute, so the
accounting is off the barrier's critical path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from diffmas.bus.messages import AgentComm, Command, CommDiag, CommTotals, Done, LinkCounts
from diffmas.plant.accounting import known_ages
from diffmas.plant.radio import AirTick, Radio, link_summary
from diffmas.plant.truth import cell_errors, unpack_cells
from diffmas.world.voronoi import nearest_owner


@dataclass
class TickRecord:
    """What one tick's accounting and ``diag/comm`` need, kept past the start of the next
    tick (see the module docstring)."""

    tick: int
    """The tick's index; -1 once accounted."""
    t: float
    air: AirTick
    positions: np.ndarray
    """(N, 2) the bodies at the tick."""
    manifest: tuple[int, ...]
    in_flight: int
    """Beacons still in flight after the tick's radio step."""
    cmds: dict[int, Command] = field(default_factory=dict)
    """The commands that answered the tick, by agent."""


@dataclass
class CommAccount:
    """What the agents' commands said, summed over the run (see :class:`CommTotals`)."""

    heard: dict[str, int] = field(default_factory=dict)
    agent_ticks: int = 0
    certified: int = 0
    radius_sum: float = 0.0
    age_sum: float = 0.0
    age_count: int = 0
    samples_offered: int = 0
    samples_delivered: int = 0
    cell_error_sum: float = 0.0
    cell_error_max: float = 0.0
    cell_error_count: int = 0
    covered_final: float = 0.0
    received: dict[str, int] = field(default_factory=dict)
    missing: int = 0


@dataclass
class Dropped:
    """The robots the plant dropped, by id as a string (the JSON key)."""

    tick: dict[str, int] = field(default_factory=dict)
    t: dict[str, float] = field(default_factory=dict)
    """Simulated time of the drop, s."""
    why: dict[str, str] = field(default_factory=dict)


class Ledger:
    """The run's accounting over ``radio``'s robots.

    ``sensors_xy`` (M, 2): the sensor mesh (for the true Voronoi cells); ``cell_area``:
    the area one sensor stands for (h²); ``n_ticks``: the control ticks of the run;
    ``diagnostics``: judge each robot's cell against the truth and build ``diag/comm``;
    ``keyed``: the robots exchange beacons over Zenoh (their ``received``/``missing``
    counts are kept)."""

    def __init__(self, radio: Radio, sensors_xy: np.ndarray, cell_area: float, n_ticks: int,
                 diagnostics: bool, keyed: bool) -> None:
        self.radio = radio
        self.sensors_xy, self.cell_area = sensors_xy, cell_area
        self.diagnostics, self.keyed = diagnostics, keyed
        self.comm = CommAccount()
        self.dropped = Dropped()
        self.record: TickRecord | None = None
        """The current tick's, until it is accounted."""
        self.tick_times = np.zeros(max(n_ticks, 1))
        """Simulated time of every tick so far (s), by tick index."""
        self.tick_transmitted = 0
        """Beacons transmitted at the current tick (for its status messages)."""
        self.tick_heard = 0
        """Beacons the robots reported hearing in the commands applied since the tick began."""
        self.unavoidable = 0
        """Ge & Cui unavoidable-collision brakes since the last obstacle frame."""
        self.samples = 0
        """P(t) samples published in status messages."""
        self.obstacle_frames = 0
        self.late_ticks = 0
        self.late_commands = 0

    # --- during the run --------------------------------------------------------------
    def open_tick(self, tick: int, t: float, air: AirTick, positions: np.ndarray, manifest: tuple[int, ...],
                  readings: int) -> None:
        """Tick ``tick`` (time ``t``) began: the radio did ``air`` with the bodies at
        ``positions`` (N, 2); ``readings`` sensor samples went to each robot of ``manifest``."""
        self.tick_times[tick] = t
        self.record = TickRecord(tick, t, air, positions, manifest, self.radio.in_flight)
        self.tick_transmitted, self.tick_heard = air.transmitted, 0
        self.comm.samples_offered += readings * len(manifest)

    def answered(self, cmd: Command) -> None:
        """``cmd`` answered the current tick: it is accounted with it."""
        if self.record is not None:
            self.record.cmds[cmd.agent] = cmd

    def applied(self, *cmds: Command) -> None:
        """``cmds`` are held by the plant from now on."""
        self.tick_heard += sum([c.heard for c in cmds])
        self.unavoidable += sum([c.unavoidable for c in cmds])

    def take_unavoidable(self) -> int:
        """The unavoidable-collision brakes since the last call (one obstacle frame's)."""
        n, self.unavoidable = self.unavoidable, 0
        return n

    def drop(self, agent: int, tick: int, t: float, why: str) -> None:
        self.dropped.tick[str(agent)] = tick
        self.dropped.t[str(agent)] = t
        self.dropped.why[str(agent)] = why

    def close(self, rec: TickRecord | None, live: list[int]) -> CommDiag | None:
        """Account the commands that answered ``rec``'s tick (once: the record is marked
        accounted; None or an accounted record does nothing); ``live``: the robots live
        now.  The tick's ``diag/comm`` message, or None with the diagnostics off."""
        if rec is None or rec.tick < 0:
            return None
        tick, air, acc, t = rec.tick, rec.air, self.comm, rec.t
        rec.tick = -1  # accounted
        m = len(self.sensors_xy)
        owner = nearest_owner(self.sensors_xy, rec.positions, rec.manifest) if self.diagnostics else None
        rows = []
        ids = sorted(rec.cmds)
        cmds = [rec.cmds[i] for i in ids]
        # Whole-tick arrays first (one unpack of every cell, one age computation over
        # every neighbour), then the per-agent sums and rows in agent order.
        cells, has_cell = unpack_cells([c.cell for c in cmds], m)
        is_live = np.isin(np.array(ids, dtype=np.int64), np.array(live, dtype=np.int64))
        union = cells[is_live[has_cell]].any(axis=0) if len(cells) else np.zeros(m, dtype=bool)
        errors = (cell_errors(cells, owner, np.array(ids, dtype=np.int64)[has_cell], self.cell_area).tolist()
                  if owner is not None else [])
        counts = [min(len(c.known), len(c.known_seq)) for c in cmds]
        ages = known_ages([c.known_seq[:k] for c, k in zip(cmds, counts)], self.tick_times[:tick + 1], tick, t)
        age_list = ages.tolist()
        at = cell_at = 0
        for j, (i, c, k) in enumerate(zip(ids, cmds, counts)):
            acc.heard[str(i)] = acc.heard.get(str(i), 0) + c.heard
            acc.agent_ticks += 1
            acc.certified += int(c.certified)
            acc.radius_sum += c.radius
            acc.samples_delivered += c.samples
            if self.keyed:
                acc.received[str(i)] = acc.received.get(str(i), 0) + c.received
                acc.missing += c.missing
            acc.age_sum += float(np.add.reduce(ages[at:at + k]))  # ndarray.sum, without its Python layer
            acc.age_count += k
            age, at = age_list[at:at + k], at + k
            if owner is None:
                continue
            err = 0.0
            if has_cell[j]:
                err = errors[cell_at]
                cell_at += 1
                acc.cell_error_sum += err
                acc.cell_error_max = max(acc.cell_error_max, err)
                acc.cell_error_count += 1
            rows.append(AgentComm(agent=i, heard=c.heard, neighbours=c.known[:k], ages=tuple(age),
                                  radius=c.radius, certified=c.certified, cell_error=err, samples=c.samples))
        covered = float(union.sum()) / m if m else 0.0
        acc.covered_final = covered
        if not self.diagnostics:
            return None
        links = link_summary(air, self.radio.senders, self.radio.receivers)
        return CommDiag(
            tick=tick, t=t, transmitted=air.transmitted, offered=air.offered, delivered=air.delivered,
            dropped=air.dropped, in_flight=rec.in_flight,
            links=LinkCounts(src=tuple(links["src"]), dst=tuple(links["dst"]), offered=tuple(links["offered"]),
                             delivered=tuple(links["delivered"]), dropped=tuple(links["dropped"])),
            agents=tuple(rows), covered=covered)

    # --- at the end --------------------------------------------------------------------
    def totals(self) -> CommTotals:
        """The radio's totals and what the robots' commands said, over the run so far."""
        radio, acc = self.radio, self.comm
        tot = radio.totals
        delivered_to = np.bincount(radio.receivers, weights=tot.delivered, minlength=radio.n)
        return CommTotals(
            transmitted=int(tot.transmitted.sum()), offered=int(tot.offered.sum()),
            delivered=int(tot.delivered.sum()), dropped=int(tot.dropped.sum()), in_flight=radio.in_flight,
            transmitted_by={str(i): int(x) for i, x in enumerate(tot.transmitted.tolist())},
            delivered_to={str(i): int(x) for i, x in enumerate(delivered_to.tolist())},
            heard=dict(sorted(acc.heard.items(), key=lambda kv: int(kv[0]))),
            agent_ticks=acc.agent_ticks, certified=acc.certified, radius_sum=acc.radius_sum,
            age_sum=acc.age_sum, age_count=acc.age_count, samples_offered=acc.samples_offered,
            samples_delivered=acc.samples_delivered, cell_error_sum=acc.cell_error_sum,
            cell_error_max=acc.cell_error_max, cell_error_count=acc.cell_error_count,
            covered_final=acc.covered_final,
            received=dict(sorted(acc.received.items(), key=lambda kv: int(kv[0]))), missing=acc.missing)

    def done(self, t: float, ticks: int, rejected: int) -> Done:
        """The run's Done at simulated time ``t`` (``ticks`` control ticks, ``rejected``
        payloads the plant refused)."""
        d = self.dropped
        return Done(t=t, ticks=ticks, dropped=dict(d.tick), rejected=rejected, samples=self.samples,
                    late_ticks=self.late_ticks, late_commands=self.late_commands, dropped_t=dict(d.t),
                    dropped_why=dict(d.why), comm=self.totals(), obstacle_frames=self.obstacle_frames)
