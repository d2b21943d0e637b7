"""When the plant advances: the lockstep barrier or the wall clock (``clock.mode``).

A :class:`Scheduling` decides when the plant node steps, opens a tick and takes a
command; the node (:mod:`diffmas.plant.node`) does the work through the operations of
:class:`Plant`.  Neither reads a clock: :meth:`Scheduling.poll` gets the wall time (s)
from the node's caller.

- :class:`Lockstep` (``clock.mode = "lockstep"``): tick k+1 begins once every live agent
  answered tick k; an agent silent for ``barrier_timeout`` wall seconds from the first
  poll after the tick began is dropped.  Reproducible bit for bit.
- :class:`Realtime` (``clock.mode = "realtime"``): no barrier; the plant advances to
  ``rate × (wall time since the first poll)``, opening each tick when its time comes; a
  command is held from when it arrives.  Ticks opened more than a control period behind
  their wall time and commands that arrive after the next tick began are counted late.
"""

from __future__ import annotations

from typing import Protocol

from diffmas.bus.keys import Keys
from diffmas.bus.messages import Command
from diffmas.bus.rejects import Rejects
from diffmas.plant.ledger import Ledger, TickRecord
from diffmas.plant.lifecycle import Lifecycle
from diffmas.plant.world import Chunk, PlantCore


class Plant(Protocol):
    """What a scheduling needs of the plant node."""

    core: PlantCore
    keys: Keys
    rejects: Rejects
    ledger: Ledger
    lifecycle: Lifecycle
    ticks: list[int]
    """The plant steps at which the agents act."""
    steps: int
    """The run's plant steps."""
    tick: int
    """The current control tick's index (-1 before the first)."""
    live: list[int]

    def open_tick(self) -> None:
        """Publish the next tick (its sensors, obstacles and each robot's state)."""

    def hold(self, *cmds: Command) -> None:
        """Hold each of ``cmds`` (one per agent) from now until its agent's next one."""

    def status(self, chunk: Chunk) -> tuple[bytes, float | None]:
        """``chunk``'s status message, encoded, with its time (counted as published)."""

    def send_status(self, status: tuple[bytes, float | None]) -> None: ...

    def publish_status(self, chunk: Chunk) -> None: ...

    def account(self, rec: TickRecord | None) -> None:
        """Account ``rec``'s tick and publish its ``diag/comm`` (once; None: nothing)."""

    def finish(self) -> None:
        """End the run: account, publish the final frames and Done."""

    def drop(self, agent: int, why: str) -> None: ...

    def tick_time(self, tick: int) -> float:
        """The simulated time (s) of control tick ``tick`` as the plant sent it."""

    def refuse(self, key: str, reason: str) -> None:
        """Refuse the command heard on ``key``: count it and tell its robot ``reason``."""


def misfit(p: Plant, key: str, cmd: Command) -> str | None:
    """Why ``cmd`` (heard on ``key``) fits no robot of the run now, or None if it may be
    taken — the checks both schedulings share; each adds its own of the tick."""
    if not p.lifecycle.running:
        return "the run is not running"
    if p.keys.agent_of(key) != cmd.agent:
        return f"the command names agent {cmd.agent} but came on robot {p.keys.agent_of(key)}'s key"
    if cmd.agent not in p.live:
        return f"robot {cmd.agent} is not in the run's manifest"
    if not 0 <= cmd.tick <= p.tick:
        return f"it answers tick {cmd.tick}, but the current tick is {p.tick}"
    if cmd.t != p.tick_time(cmd.tick):
        return f"its t {cmd.t!r} s is not tick {cmd.tick}'s time {p.tick_time(cmd.tick)!r} s"
    return None


class Scheduling(Protocol):
    poll_interval: float
    """Longest wall time (s) the node's caller may sleep between polls."""

    def begin(self) -> None:
        """The run starts (every expected node is ready)."""

    def on_command(self, key: str, cmd: Command) -> None:
        """A command decoded from ``key``: take it or count it refused."""

    def dropped(self, agent: int) -> None:
        """``agent`` was dropped (it no longer counts as live)."""

    def poll(self, now: float) -> None:
        """The wall time is ``now`` (s)."""


class Lockstep:
    """The barrier (see the module docstring)."""

    poll_interval = 0.05

    def __init__(self, plant: Plant, barrier_timeout: float) -> None:
        self.plant = plant
        self.barrier_timeout = barrier_timeout
        self.pending: dict[int, Command] = {}
        """The commands that answered the current tick, by agent."""
        self.tick_started: float | None = None
        """Wall time of the first poll after the current tick began."""

    def begin(self) -> None:
        p = self.plant
        first = p.ticks[0] if p.ticks else p.steps
        chunk = p.core.initial_chunk()
        p.core.advance(first, chunk)
        p.publish_status(chunk)
        if p.ticks:
            self._open()
            if not p.live:  # nobody to wait for
                self._complete()
        else:
            p.finish()

    def _open(self) -> None:
        self.pending = {}
        self.tick_started = None  # set by the next poll: handlers have no clock
        self.plant.open_tick()

    def on_command(self, key: str, cmd: Command) -> None:
        p = self.plant
        why = misfit(p, key, cmd)
        if why is None and cmd.tick != p.tick:
            why = f"it answers tick {cmd.tick}, but the current tick is {p.tick}"
        if why is None and cmd.agent in self.pending:
            why = f"robot {cmd.agent} already answered tick {p.tick}"
        if why is not None:
            p.refuse(key, why)
            return
        self.pending[cmd.agent] = cmd
        p.ledger.answered(cmd)
        if len(self.pending) == len(p.live):
            self._complete()

    def _complete(self) -> None:
        """Every live agent answered the tick: advance to the next one.  With no live agent
        left nobody answers, so the ticks run to the end here — a loop, in order (status
        and ``diag/comm`` of each tick before the next tick's, Done last)."""
        p = self.plant
        while True:
            p.hold(*self.pending.values())
            last = p.tick + 1 >= len(p.ticks)
            chunk = p.core.advance((p.steps if last else p.ticks[p.tick + 1]) - p.core.step)
            if last:
                p.account(p.ledger.record)
                p.publish_status(chunk)
                p.finish()
                return
            # The barrier's critical path first: the agents wait for the next tick, nobody
            # waits for this tick's status and diagnostics (same contents, sent after).
            status, record = p.status(chunk), p.ledger.record
            self._open()
            p.send_status(status)
            p.account(record)
            if p.live:
                return

    def dropped(self, agent: int) -> None:
        self.pending.pop(agent, None)
        p = self.plant
        if p.lifecycle.running and p.tick >= 0 and len(self.pending) == len(p.live):
            self._complete()

    def poll(self, now: float) -> None:
        if not self.plant.lifecycle.running:
            return
        if self.tick_started is None:
            self.tick_started = now
            return
        if now - self.tick_started > self.barrier_timeout:
            for agent in [a for a in self.plant.live if a not in self.pending]:
                self.plant.drop(agent, why="barrier timeout")


class Realtime:
    """The wall clock (see the module docstring); ``rate``: simulated seconds per wall second."""

    def __init__(self, plant: Plant, rate: float, dt: float, period: int) -> None:
        """``dt``: the plant step (s); ``period``: plant steps per control tick."""
        self.plant, self.rate, self.dt, self.period = plant, rate, dt, period
        self.poll_interval = min(0.05, 0.25 * dt * period / rate)
        self.t0_wall: float | None = None
        """Wall time of the first poll of the run: simulated time 0."""
        self._applied: dict[int, int] = {}
        """Agent → tick of the latest command held."""

    def begin(self) -> None:
        self.t0_wall = None  # the next poll starts the clock
        self.plant.publish_status(self.plant.core.initial_chunk())

    def on_command(self, key: str, cmd: Command) -> None:
        p = self.plant
        why = misfit(p, key, cmd)
        if why is None and cmd.tick <= self._applied.get(cmd.agent, -1):
            why = f"robot {cmd.agent} already has a command of tick {self._applied[cmd.agent]} held"
        if why is not None:
            p.refuse(key, why)
            return
        self._applied[cmd.agent] = cmd.tick
        if cmd.tick < p.tick:
            p.ledger.late_commands += 1
        else:
            p.ledger.answered(cmd)
        p.hold(cmd)

    def dropped(self, agent: int) -> None:
        """Nothing waits for an agent here."""

    def poll(self, now: float) -> None:
        if not self.plant.lifecycle.running:
            return
        if self.t0_wall is None:
            self.t0_wall = now
        self._advance(now, self.t0_wall)

    def _advance(self, now: float, t0: float) -> None:
        p, dt, steps = self.plant, self.dt, self.plant.steps
        target = min(steps, int((now - t0) * self.rate / dt))
        while p.core.step < target and not p.lifecycle.finished:
            nxt = p.ticks[p.tick + 1] if p.tick + 1 < len(p.ticks) else steps
            if p.core.step < nxt:
                p.publish_status(p.core.advance(min(target, nxt) - p.core.step))
            if p.core.step == nxt and nxt < steps:
                due = t0 + nxt * dt / self.rate
                if now - due > self.period * dt / self.rate:
                    p.ledger.late_ticks += 1
                p.account(p.ledger.record)  # the previous tick's, with the commands that came
                p.open_tick()
            if p.core.step >= steps:
                p.finish()
