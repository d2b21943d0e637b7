"""The plant node: owns simulated time and runs the lockstep barrier (DESIGN §4).

Each control tick it publishes the tick — sensor samples and the manifest of live
agents — and, to each live robot, its odometry together with the beacons the radio
medium (:mod:`plant.radio`) delivered to it at that tick; then it waits for every live
agent's command before advancing.  Between ticks it publishes a status with P(t) and
the bodies, so the launcher and the recorder see every plant step, and (unless
disabled) a ``diag/comm`` message: per-link counts, each agent's neighbours and their
ages, and its believed cell against its true Voronoi cell.
The node reads no clock itself: barrier timeouts are checked in :meth:`poll`,
whose caller passes the wall time in.

Realtime mode (``clock.mode = "realtime"``) drops the barrier: :meth:`poll` advances
the plant to ``rate × (wall time since start)``, publishing each tick when its time
comes; a command is held from when it arrives.  Ticks published behind their wall
time and commands that arrive after the next tick are counted as late.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import numpy as np

from bus import codec
from bus.channel import ChannelConfig
from bus.keys import Keys, is_id
from bus.messages import (AgentComm, BodyState, Command, CommDiag, CommTotals, Done, LinkCounts,
                          ObstacleFrame, ObstacleState, RunSpec, Start, Status, Tick, pack_readings)
from bus.rejects import Rejects
from bus.transport import Bus

from .accounting import known_ages
from .beacons import BeaconArrays
from .obstacles import perceived
from .radio import AirTick, Radio, link_summary
from .truth import cell_errors, true_owner, unpack_cells
from .world import Chunk, PlantCore, PlantParams


@dataclass(frozen=True)
class Schedule:
    """When agents act, in plant steps: ``start + k · period`` < ``steps``."""

    steps: int
    start: int
    period: int

    def ticks(self) -> list[int]:
        return list(range(self.start, self.steps, self.period))


@dataclass
class PlantStats:
    sent: int = 0
    heard: int = 0
    owed: int = 0
    dropped_agents: dict[str, int] = field(default_factory=dict)
    dropped_t: dict[str, float] = field(default_factory=dict)
    dropped_why: dict[str, str] = field(default_factory=dict)


@dataclass
class CommAccount:
    """What the agents' commands said, summed over the run (see :class:`CommTotals`)."""

    heard: dict[str, int] = field(default_factory=dict)
    agent_ticks: int = 0
    certified: int = 0
    radius_sum: float = 0.0
    age_sum: float = 0.0
    age_count: int = 0
    samples_sent: int = 0
    samples_delivered: int = 0
    cell_error_sum: float = 0.0
    cell_error_max: float = 0.0
    cell_error_count: int = 0
    covered_final: float = 0.0
    received: dict[str, int] = field(default_factory=dict)
    missing: int = 0


@dataclass
class TickRecord:
    """What one tick's accounting and ``diag/comm`` need, kept past the start of the next
    tick: in lockstep the plant sends tick k+1 first and accounts tick k after, while the
    agents compute (the accounting is off the barrier's critical path)."""

    tick: int
    t: float
    air: AirTick
    positions: np.ndarray
    """(N, 2) the bodies at the tick."""
    manifest: tuple[int, ...]
    in_flight: int
    """Beacons still in flight after the tick's radio step."""
    cmds: dict[int, Command] = field(default_factory=dict)
    """The commands that answered the tick, by agent."""


class PlantNode:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        params: PlantParams,
        positions: np.ndarray,
        schedule: Schedule,
        barrier_timeout: float = 10.0,
        expect: set[str] | None = None,
        realtime: bool = False,
        rate: float = 1.0,
        channel: ChannelConfig | None = None,
        diagnostics: bool = True,
        keyed: bool = False,
        spec: RunSpec | None = None,
    ) -> None:
        """``expect``: the nodes ("agent/3", "recorder/0") whose ``ready`` token must be
        seen before tick 0; None to take the list from the launcher's Start message.
        ``channel``: the beacon channel model (default: ideal broadcast); ``diagnostics``:
        publish ``diag/comm`` every tick; ``keyed``: the robots exchange their beacons over
        Zenoh (comm.beacons = "keyed"): each state message names the beacons the robot hears
        instead of carrying them; ``spec``: the run's resolved scenario, published on
        ``plant/scenario`` at the start and again just before Done (for recorders)."""
        self.bus, self.keys, self.schedule = bus, keys, schedule
        self.core = PlantCore(params, positions)
        self.n = len(positions)
        self.barrier_timeout = barrier_timeout
        self.live: list[int] = list(range(self.n))
        self.ticks = schedule.ticks()
        self.tick = -1
        self.pending: dict[int, Command] = {}
        self.tick_started: float | None = None
        self.expect: set[str] | None = set(expect) if expect is not None else None
        self.seen: set[str] = set()
        """Nodes ("role/id") whose ``ready`` token is up."""
        self.started = False
        self.finished = False
        self.stats = PlantStats()
        self.rejects = Rejects(keys, "plant/0")
        self.samples = 0
        self._sent_tick = 0
        self._heard_tick = 0
        self.realtime, self.rate = realtime, rate
        self.poll_interval = min(0.05, 0.25 * params.dt * schedule.period / rate) if realtime else 0.05
        self._t0_wall: float | None = None
        self._applied: dict[int, int] = {}
        self.late_ticks = 0
        self.late_commands = 0
        self.radio = Radio(channel if channel is not None else ChannelConfig(seed=params.seed), self.n,
                           schedule.period * params.dt)
        self.diagnostics = diagnostics
        self.keyed = keyed
        self.spec = spec
        self.comm = CommAccount()
        self._record: TickRecord | None = None
        """The current tick's, until it is accounted."""
        self._tick_times = np.zeros(max(len(self.ticks), 1))
        """Simulated time of every tick so far (s), by tick index."""
        self._sensors_xy = self.core.grid.nodes
        self._cell_area = self.core.grid.h ** 2
        self._unavoidable = 0
        self.obstacle_frames = 0
        bus.subscribe(keys.start, self._on_start)
        bus.subscribe(keys.all_cmds, self._on_cmd)
        bus.watch_tokens(keys.all_ready, self._on_token)
        bus.watch_tokens(keys.all_alive, self._on_token)

    # --- lifecycle -----------------------------------------------------------------
    def _on_start(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(Start, key, payload)
        if msg is None:
            return
        if self.expect is None:
            self.expect = set(msg.expect)
            self._maybe_begin()

    def _on_token(self, key: str, alive: bool) -> None:
        parsed = self.keys.parse_token(key)
        if parsed is None:
            return
        kind, role, ident, _ = parsed
        if alive:
            if kind == "ready":
                self.seen.add(f"{role}/{ident}")
                self._maybe_begin()
            return
        if kind == "ready":
            self.seen.discard(f"{role}/{ident}")
        if role == "agent" and is_id(ident) and self.started:
            self._drop(int(ident), why="lost liveliness")

    def _maybe_begin(self) -> None:
        if self.started or self.expect is None or not self.expect <= self.seen:
            return
        self.started = True
        self._publish_spec()
        if self.realtime:
            self._t0_wall = None  # the next poll starts the clock
            self._publish_status(self.core.initial_chunk())
            return
        first = self.ticks[0] if self.ticks else self.schedule.steps
        chunk = self.core.initial_chunk()
        self.core.advance(first, chunk)
        self._publish_status(chunk)
        if self.ticks:
            self._begin_tick()
            if not self.live:  # nobody to wait for
                self._complete_tick()
        else:
            self._finish()

    # --- the barrier ---------------------------------------------------------------
    def _begin_tick(self) -> None:
        if self.realtime:
            self._flush_diag(self._record)  # the previous tick's, with the commands that came
        self.tick += 1
        self.pending = {}
        self._sent_tick = self._heard_tick = 0
        self.tick_started = None  # set by the next poll: handlers have no clock
        manifest = tuple(self.live)
        core = self.core
        t = core.t
        readings = core.readings()
        b = core.bodies
        self._tick_times[self.tick] = t
        positions = b.p.copy()
        air = self.radio.step(self.tick, t, positions, manifest)
        self._record = TickRecord(self.tick, t, air, positions, manifest, self.radio.in_flight)
        self._sent_tick = air.sent
        self.stats.sent += air.sent
        self.stats.owed += air.offered
        self.comm.samples_sent += len(readings) * len(manifest)
        self.bus.publish(self.keys.tick, codec.encode(Tick(
            tick=self.tick, t=t, live=manifest, sensors=pack_readings(readings))), t)
        seen = self._publish_obstacles(t)
        arrays = BeaconArrays(self.tick, air.transmitted, self.radio.stamp)
        keep_from = self.radio.oldest_in_flight(self.tick + 1)
        p_now, v_now = b.p.tolist(), b.v.tolist()
        for i in self.live:
            senders, seqs = air.heard_by(i)
            pos, vel = (p_now[i][0], p_now[i][1]), (v_now[i][0], v_now[i][1])
            sees = seen[i] if seen else ()
            if self.keyed:  # the robot takes the beacons named from what Zenoh delivered
                state = BodyState(tick=self.tick, t=t, agent=i, position=pos, velocity=vel, heard=(),
                                  expect=tuple(senders.tolist()), expect_seq=tuple(seqs.tolist()),
                                  keep_from=keep_from, transmit=bool(air.transmitted[i]), obstacles=sees)
            else:
                state = BodyState(tick=self.tick, t=t, agent=i, position=pos, velocity=vel,
                                  heard=arrays.heard(i, senders, seqs), obstacles=sees)  # type: ignore[arg-type]
            self.bus.publish(self.keys.state(i), codec.encode(state), t)

    def _on_cmd(self, key: str, payload: bytes) -> None:
        cmd = self.rejects.decode(Command, key, payload)
        if cmd is None:
            return
        if self.realtime:
            self._on_cmd_realtime(key, cmd)
            return
        if (not self.started or self.finished or cmd.tick != self.tick
                or cmd.agent not in self.live or cmd.agent in self.pending
                or self.keys.agent_of(key) != cmd.agent):
            self.rejects.count(key)
            return
        self.pending[cmd.agent] = cmd
        if self._record is not None:
            self._record.cmds[cmd.agent] = cmd
        if len(self.pending) == len(self.live):
            self._complete_tick()

    def _complete_tick(self) -> None:
        """Every live agent answered the tick: advance to the next one.  With no live agent
        left nobody answers, so the ticks run to the end here — a loop, in order (status
        and ``diag/comm`` of each tick before the next tick's, Done last)."""
        while True:
            for i, cmd in self.pending.items():
                self.core.bodies.hold(i, cmd.acceleration, cmd.spray)
                self._heard_tick += cmd.heard
                self._unavoidable += cmd.unavoidable
            self.stats.heard += self._heard_tick
            nxt = self.ticks[self.tick + 1] if self.tick + 1 < len(self.ticks) else self.schedule.steps
            chunk = self.core.advance(nxt - self.core.step)
            if self.tick + 1 >= len(self.ticks):
                self._flush_diag(self._record)
                self._publish_status(chunk)
                self._finish()
                return
            # The barrier's critical path first: the agents wait for the next tick, nobody
            # waits for this tick's status and diagnostics (same contents, sent after).
            status, done = self._status(chunk), self._record
            self._begin_tick()
            self._send_status(status)
            self._flush_diag(done)
            if self.live:
                return

    # --- realtime --------------------------------------------------------------------
    def _on_cmd_realtime(self, key: str, cmd: Command) -> None:
        if (not self.started or self.finished or cmd.tick > self.tick or cmd.agent not in self.live
                or self.keys.agent_of(key) != cmd.agent or cmd.tick <= self._applied.get(cmd.agent, -1)):
            self.rejects.count(key)
            return
        self._applied[cmd.agent] = cmd.tick
        if cmd.tick < self.tick:
            self.late_commands += 1
        elif self._record is not None:
            self._record.cmds[cmd.agent] = cmd
        self.core.bodies.hold(cmd.agent, cmd.acceleration, cmd.spray)
        self._heard_tick += cmd.heard
        self.stats.heard += cmd.heard
        self._unavoidable += cmd.unavoidable

    def _advance_realtime(self, now: float) -> None:
        dt = self.core.params.dt
        steps = self.schedule.steps
        target = min(steps, int((now - self._t0_wall) * self.rate / dt))
        while self.core.step < target and not self.finished:
            nxt = self.ticks[self.tick + 1] if self.tick + 1 < len(self.ticks) else steps
            if self.core.step < nxt:
                self._publish_status(self.core.advance(min(target, nxt) - self.core.step))
            if self.core.step == nxt and nxt < steps:
                due = self._t0_wall + nxt * dt / self.rate
                if now - due > self.schedule.period * dt / self.rate:
                    self.late_ticks += 1
                self._begin_tick()
            if self.core.step >= steps:
                self._finish()

    def _drop(self, agent: int, why: str) -> None:
        if agent not in self.live:
            return
        self.live.remove(agent)
        self.core.bodies.halt(agent)
        self.stats.dropped_agents[str(agent)] = max(self.tick, 0)
        self.stats.dropped_t[str(agent)] = self.core.t
        self.stats.dropped_why[str(agent)] = why
        self.pending.pop(agent, None)
        if (not self.realtime and self.started and not self.finished and self.tick >= 0
                and len(self.pending) == len(self.live)):
            self._complete_tick()

    def poll(self, now: float) -> None:
        """Called by the runner with the wall time (s); drops agents late past the timeout."""
        if self.realtime:
            if self.started and not self.finished:
                if self._t0_wall is None:
                    self._t0_wall = now
                self._advance_realtime(now)
            return
        if self.finished or not self.started:
            return
        if self.tick_started is None:
            self.tick_started = now
            return
        if now - self.tick_started > self.barrier_timeout:
            for agent in [a for a in self.live if a not in self.pending]:
                self._drop(agent, why="barrier timeout")

    # --- outputs -------------------------------------------------------------------
    def _publish_obstacles(self, t: float, final: bool = False) -> list[tuple[ObstacleState, ...]]:
        """Publish ``plant/obstacles`` (states at t, safety since the last frame); return,
        per robot, the obstacles it perceives.

        Perception is delivered inside each robot's BodyState rather than having agents
        subscribe to the frame: sensing is part of the simulated world (like the radio
        medium, :mod:`plant.radio`), the plant knows the ground truth to cut at the
        sensing range, and one message per agent per tick keeps an agent's wake-ups at
        two per tick (DESIGN §5).  The frame itself is for the recorder and the metrics.
        """
        core = self.core
        obstacles, safety = core.params.obstacles, core.safety
        if safety is None:
            return []
        states = []
        for o in obstacles:
            pos, vel, verts = o.pose(t)
            states.append(ObstacleState(
                id=o.ident, kind=o.shape.kind, center=(float(pos[0]), float(pos[1])),
                velocity=(float(vel[0]), float(vel[1])), radius=o.shape.radius,
                vertices=tuple((float(x), float(y)) for x, y in verts), angle=o.angle, risk=o.risk,
                moving=o.motion.moves))
        st = safety.take()
        self.bus.publish(self.keys.obstacles, codec.encode(ObstacleFrame(
            tick=self.tick + 1 if final else max(self.tick, 0), t=t, obstacles=tuple(states),
            collisions=st.collisions, robot_collisions=st.robot_collisions,
            min_clearance=st.min_clearance if np.isfinite(st.min_clearance) else None,
            min_robot_distance=st.min_robot_distance if np.isfinite(st.min_robot_distance) else None,
            forbidden_time=st.forbidden_time, contact_time=st.contact_time, unavoidable=self._unavoidable)), t)
        self.obstacle_frames += 1
        self._unavoidable = 0
        if final:
            return []
        mask = perceived(obstacles, t, core.bodies.p, core.params.sensing_range)
        return [tuple(states[k] for k in np.flatnonzero(row)) for row in mask]

    def _status(self, chunk: Chunk) -> tuple[bytes, float | None]:
        """The encoded status of ``chunk`` and its simulated time (its last sample's; counted
        as published: send it with :meth:`_send_status`)."""
        self.samples += len(chunk.t)
        return codec.encode(Status(
            tick=max(self.tick, 0), t=tuple(chunk.t), P=tuple(chunk.P), traj_t=tuple(chunk.traj_t),
            positions=tuple(chunk.positions), sprayed=self.core.sprayed, overdose=self.core.overdose(),
            sent=self._sent_tick, heard=self._heard_tick)), (float(chunk.t[-1]) if len(chunk.t) else None)

    def _send_status(self, status: tuple[bytes, float | None]) -> None:
        self.bus.publish(self.keys.status, *status)

    def _publish_status(self, chunk: Chunk) -> None:
        self._send_status(self._status(chunk))

    def _flush_diag(self, rec: TickRecord | None) -> None:
        """Account the commands that answered ``rec``'s tick; publish its ``diag/comm``
        (once: the record is marked accounted)."""
        if rec is None or rec.tick < 0:
            return
        tick, air, acc, t = rec.tick, rec.air, self.comm, rec.t
        rec.tick = -1  # accounted
        m = len(self._sensors_xy)
        owner = true_owner(self._sensors_xy, rec.positions, rec.manifest) if self.diagnostics else None
        rows = []
        ids = sorted(rec.cmds)
        cmds = [rec.cmds[i] for i in ids]
        # Whole-tick arrays first (one unpack of every cell, one age computation over
        # every neighbour), then the per-agent sums and rows in agent order, as before.
        cells, has_cell = unpack_cells([c.cell for c in cmds], m)
        live = np.isin(np.array(ids, dtype=np.int64), np.array(self.live, dtype=np.int64))
        union = cells[live[has_cell]].any(axis=0) if len(cells) else np.zeros(m, dtype=bool)
        errors = (cell_errors(cells, owner, np.array(ids, dtype=np.int64)[has_cell], self._cell_area).tolist()
                  if owner is not None else [])
        counts = [min(len(c.known), len(c.known_seq)) for c in cmds]
        ages = known_ages([c.known_seq[:k] for c, k in zip(cmds, counts)], self._tick_times[:tick + 1], tick, t)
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
            acc.age_sum += float(ages[at:at + k].sum())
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
        if self.diagnostics:
            links = link_summary(air, self.radio.senders, self.radio.receivers)
            self.bus.publish(self.keys.diag_comm, codec.encode(CommDiag(
                tick=tick, t=t, sent=air.sent, offered=air.offered, delivered=air.delivered,
                dropped=air.dropped, in_flight=rec.in_flight,
                links=LinkCounts(src=tuple(links["src"]), dst=tuple(links["dst"]), sent=tuple(links["sent"]),
                                 delivered=tuple(links["delivered"]), dropped=tuple(links["dropped"])),
                agents=tuple(rows), covered=covered)), t)

    def comm_totals(self) -> CommTotals:
        tot, acc, radio = self.radio.totals, self.comm, self.radio
        delivered_to = np.bincount(radio.receivers, weights=tot.delivered, minlength=self.n)
        return CommTotals(
            sent=int(tot.transmitted.sum()), offered=int(tot.sent.sum()), delivered=int(tot.delivered.sum()),
            dropped=int(tot.dropped.sum()), in_flight=radio.in_flight,
            sent_by={str(i): int(x) for i, x in enumerate(tot.transmitted.tolist())},
            delivered_to={str(i): int(x) for i, x in enumerate(delivered_to.tolist())},
            heard=dict(sorted(acc.heard.items(), key=lambda kv: int(kv[0]))),
            agent_ticks=acc.agent_ticks, certified=acc.certified, radius_sum=acc.radius_sum,
            age_sum=acc.age_sum, age_count=acc.age_count, samples_sent=acc.samples_sent,
            samples_delivered=acc.samples_delivered, cell_error_sum=acc.cell_error_sum,
            cell_error_max=acc.cell_error_max, cell_error_count=acc.cell_error_count,
            covered_final=acc.covered_final,
            received=dict(sorted(acc.received.items(), key=lambda kv: int(kv[0]))), missing=acc.missing)

    def _publish_spec(self) -> None:
        if self.spec is not None:
            self.bus.publish(self.keys.scenario, codec.encode(msgspec.structs.replace(self.spec, t=self.core.t)),
                             self.core.t)

    def _finish(self) -> None:
        self._flush_diag(self._record)
        self._publish_obstacles(self.core.t, final=True)
        self.finished = True
        self._publish_spec()
        self.rejects.publish(self.bus)
        self.bus.publish(self.keys.done, codec.encode(Done(
            t=self.core.t, ticks=len(self.ticks), dropped=dict(self.stats.dropped_agents),
            rejected=self.rejects.total, sent=self.stats.sent, heard=self.stats.heard,
            owed=self.stats.owed, samples=self.samples, late_ticks=self.late_ticks,
            late_commands=self.late_commands, dropped_t=dict(self.stats.dropped_t),
            dropped_why=dict(self.stats.dropped_why), comm=self.comm_totals(),
            obstacle_frames=self.obstacle_frames)), self.core.t)
