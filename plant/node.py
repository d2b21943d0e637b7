"""The plant node: owns simulated time and runs the lockstep barrier (DESIGN §4).

Each control tick it publishes the tick — sensor samples, the manifest of live
agents, and the radio medium's beacons (one per live robot, stamped with its
odometry) — and each live robot's odometry, then waits for every live agent's
command before advancing.  Between ticks it publishes a status with
P(t) and the bodies, so the launcher and the recorder see every plant step.
The node reads no clock itself: barrier timeouts are checked in :meth:`poll`,
whose caller passes the wall time in.

Realtime mode (``clock.mode = "realtime"``) drops the barrier: :meth:`poll` advances
the plant to ``rate × (wall time since start)``, publishing each tick when its time
comes; a command is held from when it arrives.  Ticks published behind their wall
time and commands that arrive after the next tick are counted as late.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bus import codec
from bus.keys import Keys, is_id
from bus.messages import Beacon, BodyState, Command, Done, Start, Status, Tick
from bus.transport import Bus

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
    rejected: int = 0
    sent: int = 0
    heard: int = 0
    owed: int = 0
    dropped_agents: dict[str, int] = field(default_factory=dict)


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
    ) -> None:
        """``expect``: the nodes ("agent/3", "recorder/0") whose ``ready`` token must be
        seen before tick 0; None to take the list from the launcher's Start message."""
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
        self.samples = 0
        self._sent_tick = 0
        self._heard_tick = 0
        self._manifest: tuple[int, ...] = ()
        self.realtime, self.rate = realtime, rate
        self.poll_interval = min(0.05, 0.25 * params.dt * schedule.period / rate) if realtime else 0.05
        self._t0_wall: float | None = None
        self._applied: dict[int, int] = {}
        self.late_ticks = 0
        self.late_commands = 0
        bus.subscribe(keys.start, self._on_start)
        bus.subscribe(keys.all_cmds, self._on_cmd)
        bus.watch_tokens(keys.all_ready, self._on_token)
        bus.watch_tokens(keys.all_alive, self._on_token)

    # --- lifecycle -----------------------------------------------------------------
    def _on_start(self, key: str, payload: bytes) -> None:
        try:
            msg = codec.decode(Start, payload)
        except codec.MessageError:
            self.stats.rejected += 1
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
        else:
            self._finish()

    # --- the barrier ---------------------------------------------------------------
    def _begin_tick(self) -> None:
        self.tick += 1
        self.pending = {}
        self._sent_tick = self._heard_tick = 0
        self.tick_started = None  # set by the next poll: handlers have no clock
        self._manifest = tuple(self.live)
        core = self.core
        t = core.t
        readings = core.readings()
        b = core.bodies
        beacons = tuple(Beacon(agent=i, seq=self.tick, position=(float(b.p[i, 0]), float(b.p[i, 1])))
                        for i in self._manifest)
        self.bus.publish(self.keys.tick, codec.encode(Tick(
            tick=self.tick, t=t, live=self._manifest, sensors=tuple(readings.tolist()), beacons=beacons)))
        for i in self.live:
            self.bus.publish(self.keys.state(i), codec.encode(BodyState(
                tick=self.tick, t=t, agent=i,
                position=(float(b.p[i, 0]), float(b.p[i, 1])),
                velocity=(float(b.v[i, 0]), float(b.v[i, 1])))))
        if not self.live and not self.realtime:
            self._complete_tick()

    def _on_cmd(self, key: str, payload: bytes) -> None:
        try:
            cmd = codec.decode(Command, payload)
        except codec.MessageError:
            self.stats.rejected += 1
            return
        if self.realtime:
            self._on_cmd_realtime(key, cmd)
            return
        if (not self.started or self.finished or cmd.tick != self.tick
                or cmd.agent not in self.live or cmd.agent in self.pending
                or self.keys.agent_of(key) != cmd.agent):
            self.stats.rejected += 1
            return
        self.pending[cmd.agent] = cmd
        if len(self.pending) == len(self.live):
            self._complete_tick()

    def _complete_tick(self) -> None:
        for i, cmd in self.pending.items():
            self.core.bodies.hold(i, cmd.acceleration, cmd.spray)
            self._heard_tick += cmd.heard
        live = len(self._manifest)
        self._sent_tick = live  # one beacon per live robot's radio
        self.stats.owed += live * (live - 1)
        self.stats.sent += live
        self.stats.heard += self._heard_tick
        nxt = self.ticks[self.tick + 1] if self.tick + 1 < len(self.ticks) else self.schedule.steps
        chunk = self.core.advance(nxt - self.core.step)
        self._publish_status(chunk)
        if self.tick + 1 < len(self.ticks):
            self._begin_tick()
        else:
            self._finish()

    # --- realtime --------------------------------------------------------------------
    def _on_cmd_realtime(self, key: str, cmd: Command) -> None:
        if (not self.started or self.finished or cmd.tick > self.tick or cmd.agent not in self.live
                or self.keys.agent_of(key) != cmd.agent or cmd.tick <= self._applied.get(cmd.agent, -1)):
            self.stats.rejected += 1
            return
        self._applied[cmd.agent] = cmd.tick
        if cmd.tick < self.tick:
            self.late_commands += 1
        self.core.bodies.hold(cmd.agent, cmd.acceleration, cmd.spray)
        self._heard_tick += cmd.heard
        self.stats.heard += cmd.heard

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
                live = len(self._manifest)
                self.stats.owed += live * (live - 1)
                self.stats.sent += live
            if self.core.step >= steps:
                self._finish()

    def _drop(self, agent: int, why: str) -> None:
        if agent not in self.live:
            return
        self.live.remove(agent)
        self.core.bodies.halt(agent)
        self.stats.dropped_agents[str(agent)] = max(self.tick, 0)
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
    def _publish_status(self, chunk: Chunk) -> None:
        self.samples += len(chunk.t)
        self.bus.publish(self.keys.status, codec.encode(Status(
            tick=max(self.tick, 0), t=tuple(chunk.t), P=tuple(chunk.P), traj_t=tuple(chunk.traj_t),
            positions=tuple(chunk.positions), sprayed=self.core.sprayed, overdose=self.core.overdose(),
            sent=self._sent_tick, heard=self._heard_tick)))

    def _finish(self) -> None:
        self.finished = True
        self.bus.publish(self.keys.done, codec.encode(Done(
            t=self.core.t, ticks=len(self.ticks), dropped=dict(self.stats.dropped_agents),
            rejected=self.stats.rejected, sent=self.stats.sent, heard=self.stats.heard,
            owed=self.stats.owed, samples=self.samples, late_ticks=self.late_ticks,
            late_commands=self.late_commands)))
