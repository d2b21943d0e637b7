"""The plant node: owns simulated time; a thin adapter between the bus and the pure cores.

Each control tick it publishes to each live robot one message holding all it needs for
the tick — the sensor samples, its odometry, the beacons the radio medium
(:mod:`diffmas.plant.radio`) delivered to it at that tick — and, for the observers, the tick
(sensor samples, the manifest of live agents); it holds each agent's command under
zero-order hold.  Between ticks it publishes a status with P(t) and the bodies,
so the launcher and the recorder see every plant step, and (unless disabled) a
``diag/comm`` message: per-link counts, each agent's neighbours and their ages, and its
believed cell against its true Voronoi cell.

The parts: :class:`diffmas.plant.world.PlantCore` steps the world, :class:`diffmas.plant.radio.Radio`
is the medium, :class:`diffmas.plant.ledger.Ledger` counts (and builds ``diag/comm`` and Done),
:class:`diffmas.plant.lifecycle.Lifecycle` is the run's state (waiting → running → finished),
and a :mod:`diffmas.plant.scheduling` strategy decides when to advance: :class:`Lockstep` (the
barrier: wait for every live agent's command) or :class:`Realtime` (the wall clock).
The node reads no clock itself: :meth:`PlantNode.poll`'s caller passes the wall time in.

Before the run each agent says Hello with its protocol version; the plant answers with a
Welcome (its own version, the resolved scenario) and refuses an agent whose version
differs.  A robot's ``ready`` token counts only once the plant has welcomed it: a token
with no accepted Hello behind it is counted rejected and answered with a refusing
Welcome ("declared ready without a Hello"), and the plant's own ``ready`` token waits
(:attr:`PlantNode.welcomed`) until every robot of the run is welcomed — so the launcher
never starts a run that an unwelcomed robot would stall.

What the plant does to a robot that the robot could not otherwise learn is told on its
``agent/<id>/notice`` key (:class:`diffmas.bus.messages.Notice`): a command refused (at most one
notice per robot per tick) and the robot dropped from the run (barrier timeout, lost
liveliness, controller fault).  An agent's Fault (its controller failed) ends the run at
once: Done's ``reason`` is ``"fault: ..."``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import msgspec
import numpy as np

from diffmas.bus import codec
from diffmas.bus.keys import Keys, is_id
from diffmas.bus.messages import (
    PROTOCOL_VERSION,
    AgentTick,
    Command,
    Fault,
    Hello,
    Notice,
    ObstacleFrame,
    ObstacleState,
    RunSpec,
    Start,
    Status,
    Tick,
    Welcome,
    pack_readings,
)
from diffmas.bus.node import Node
from diffmas.bus.rejects import Rejects
from diffmas.bus.transport import Bus
from diffmas.plant.beacons import HeardColumns
from diffmas.plant.ledger import Ledger, TickRecord
from diffmas.plant.lifecycle import Lifecycle, Phase
from diffmas.plant.obstacles import perceived
from diffmas.plant.radio import Radio
from diffmas.plant.scheduling import Lockstep, Realtime, Scheduling
from diffmas.plant.world import Chunk, PlantCore, PlantParams
from diffmas.world.radio_channel import ChannelConfig


@dataclass(frozen=True)
class Schedule:
    """When agents act, in plant steps: ``start + k · period`` < ``steps``."""

    steps: int
    start: int
    period: int

    def ticks(self) -> list[int]:
        return list(range(self.start, self.steps, self.period))


def _version_refusal(robot: int, protocol: int) -> str:
    """Why a Hello of ``protocol`` from ``robot`` is refused, in words (the Welcome's reason)."""
    return f"agent {robot} speaks protocol version {protocol}; this plant speaks protocol version {PROTOCOL_VERSION}"


class PlantNode(Node):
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
        ``barrier_timeout``: wall seconds the lockstep barrier waits for an agent;
        ``realtime``: advance with the wall clock at ``rate`` instead (:mod:`diffmas.plant.scheduling`).
        ``channel``: the beacon channel model (default: ideal broadcast); ``diagnostics``:
        publish ``diag/comm`` every tick; ``keyed``: the robots exchange their beacons over
        Zenoh (comm.beacons = "keyed"): each AgentTick names the beacons the robot hears
        instead of carrying them; ``spec``: the run's resolved scenario, published on
        ``plant/scenario`` at the start and again just before Done (for recorders)."""
        self.bus, self.keys, self.schedule = bus, keys, schedule
        self.core = PlantCore(params, positions)
        self.n = len(positions)
        self.live: list[int] = list(range(self.n))
        self._tick_keys = [keys.agent_tick(i) for i in range(self.n)]
        """Each robot's ``agent/<id>/tick`` key."""
        self.ticks = schedule.ticks()
        self.steps = schedule.steps
        self.tick = -1
        self.expect: set[str] | None = set(expect) if expect is not None else None
        self.seen: set[str] = set()
        """Nodes ("role/id") whose ``ready`` token is up."""
        self.lifecycle = Lifecycle()
        self.rejects = Rejects(keys, "plant/0")
        self.radio = Radio(channel if channel is not None else ChannelConfig(seed=params.seed), self.n,
                           schedule.period * params.dt)
        self.keyed = keyed
        self.spec = spec
        self.ledger = Ledger(self.radio, self.core.grid.nodes, self.core.grid.h ** 2, len(self.ticks),
                             diagnostics, keyed)
        self.scheduling: Scheduling = (Realtime(self, rate, params.dt, schedule.period) if realtime
                                       else Lockstep(self, barrier_timeout))
        self.refusals: dict[int, str] = {}
        """Robots refused → why: their Hello named another protocol version, or their
        ``ready`` token came with no Hello.  Never counted ready until a valid Hello."""
        self.admitted: set[int] = set()
        """Robots whose Hello the plant accepted (the plant's own record of its Welcomes)."""
        self._unadmitted: set[int] = set()
        """Robots whose ``ready`` token is up but that are not admitted (yet)."""
        self._refused_at: set[int] = set()
        """Robots told of a refused command at the current tick (one notice per tick)."""
        bus.subscribe(keys.start, self._on_start)
        bus.subscribe(keys.all_cmds, self._on_cmd)
        bus.subscribe(keys.all_hellos, self._on_hello)
        bus.subscribe(keys.all_faults, self._on_fault)
        bus.watch_tokens(keys.all_ready, self._on_token)
        bus.watch_tokens(keys.all_alive, self._on_token)

    @property
    def started(self) -> bool:
        """The run has begun (it may have finished since)."""
        return not self.lifecycle.waiting

    @property
    def finished(self) -> bool:
        return self.lifecycle.finished

    @property
    def welcomed(self) -> bool:
        """Every robot of the run is admitted: the plant's ``ready`` token may go up
        (:func:`diffmas.bus.runner.serve_group` waits for this)."""
        return len(self.admitted) == self.n

    @property
    def poll_interval(self) -> float:
        return self.scheduling.poll_interval

    def poll(self, now: float) -> None:
        """Called by the runner with the wall time (s): the barrier's timeouts, or the
        realtime clock's steps."""
        self.scheduling.poll(now)

    def reject(self, key: str) -> None:
        self.rejects.count(key)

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
        robot = int(ident) if role == "agent" and is_id(ident) else None
        if alive:
            if kind == "ready":
                if robot is not None and robot not in self.admitted:
                    self._not_admitted(key, robot)
                    return
                self.seen.add(f"{role}/{ident}")
                self._maybe_begin()
            return
        if kind == "ready":
            self.seen.discard(f"{role}/{ident}")
            if robot is not None:
                self._unadmitted.discard(robot)
        if role == "agent" and is_id(ident) and self.lifecycle.running:  # agents leave after Done: no drop
            self.drop(int(ident), why="lost liveliness")

    def _not_admitted(self, key: str, robot: int) -> None:
        """``robot``'s ``ready`` token is up but the plant never welcomed it: count it,
        keep it out of the run, and say why on its ``welcome`` key (the launcher hears it
        too).  A later valid Hello admits it while its token is still up."""
        self.rejects.count(key)
        if not 0 <= robot < self.n:
            return
        self._unadmitted.add(robot)
        why = self.refusals.setdefault(robot, "declared ready without a Hello")
        self.bus.publish(self.keys.welcome(robot), codec.encode(
            Welcome(agent=robot, protocol=PROTOCOL_VERSION, accepted=False, reason=why)))

    def _maybe_begin(self) -> None:
        if not self.lifecycle.waiting or self.expect is None or not self.expect <= self.seen:
            return
        self.lifecycle.to(Phase.RUNNING)
        self._publish_spec()
        self.scheduling.begin()

    def _on_cmd(self, key: str, payload: bytes) -> None:
        try:
            cmd = codec.decode(Command, payload)
        except codec.MessageError as e:
            self.refuse(key, f"the command does not decode: {e}")
            return
        self.scheduling.on_command(key, cmd)

    def tick_time(self, tick: int) -> float:
        """The simulated time (s) of control tick ``tick``, exactly as its messages carry it."""
        return self.core.time_at(self.ticks[tick])

    def refuse(self, key: str, reason: str) -> None:
        """Refuse the command heard on ``key``: count it, and tell its robot why with a
        ``refused`` notice (once per robot per tick; only to a robot of this run — a key
        naming no robot of the run gets no answer)."""
        self.rejects.count(key)
        robot = self.keys.agent_of(key)
        if robot is None or not 0 <= robot < self.n or robot in self._refused_at:
            return
        self._refused_at.add(robot)
        self._notify(robot, "refused", reason)

    def _notify(self, robot: int, kind: Literal["refused", "dropped"], reason: str) -> None:
        t = self.core.t
        self.bus.publish(self.keys.notice(robot), codec.encode(
            Notice(agent=robot, tick=max(self.tick, 0), t=t, kind=kind, reason=reason)), t)

    def _on_hello(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(Hello, key, payload)
        if msg is None:
            return
        if self.keys.agent_of(key) != msg.agent or not 0 <= msg.agent < self.n:
            self.rejects.count(key)
            return
        robot = msg.agent
        if not self.lifecycle.waiting:
            # Who takes part is settled at the start: a Hello later (a late retry, or
            # another process on the robot's key) is answered but changes nobody's place.
            self._answer_late_hello(robot, msg.protocol)
            return
        if msg.protocol != PROTOCOL_VERSION:
            self.rejects.count(key)
            why = _version_refusal(robot, msg.protocol)
            self.refusals[robot] = why
            self.admitted.discard(robot)
            if f"agent/{robot}" in self.seen:  # its token stays up, but it is not ready any more
                self.seen.discard(f"agent/{robot}")
                self._unadmitted.add(robot)
            welcome = Welcome(agent=robot, protocol=PROTOCOL_VERSION, accepted=False, reason=why)
        else:
            self.refusals.pop(robot, None)
            self.admitted.add(robot)
            welcome = Welcome(agent=robot, protocol=PROTOCOL_VERSION, accepted=True,
                              scenario=self.spec.scenario if self.spec is not None else {})
        self.bus.publish(self.keys.welcome(robot), codec.encode(welcome))
        if welcome.accepted and robot in self._unadmitted:  # its token came first
            self._unadmitted.discard(robot)
            self.seen.add(f"agent/{robot}")
            self._maybe_begin()

    def _answer_late_hello(self, robot: int, protocol: int) -> None:
        """Answer a Hello heard once the run has begun: accepted only for a robot of the
        run that speaks this version; counted otherwise."""
        why = ""
        if protocol != PROTOCOL_VERSION:
            why = _version_refusal(robot, protocol)
        elif robot not in self.admitted:
            why = "the run has begun without this robot"
        if why:
            self.rejects.count(self.keys.hello(robot))
        self.bus.publish(self.keys.welcome(robot), codec.encode(Welcome(
            agent=robot, protocol=PROTOCOL_VERSION, accepted=not why, reason=why,
            scenario=self.spec.scenario if self.spec is not None and not why else {})))

    def _on_fault(self, key: str, payload: bytes) -> None:
        msg = self.rejects.decode(Fault, key, payload)
        if msg is None:
            return
        if self.keys.agent_of(key) != msg.agent or not self.lifecycle.running:
            self.rejects.count(key)
            return
        if msg.agent in self.live:
            self._notify(msg.agent, "dropped", f"controller fault: {msg.error}")
        self.finish(reason=f"fault: {msg.error}")

    def drop(self, agent: int, why: str) -> None:
        """Drop ``agent`` from the run: its body halts, nobody waits for it any more; its
        robot (and whoever listens: the launcher prints it) hears a ``dropped`` notice."""
        if agent not in self.live:
            return
        self.live.remove(agent)
        self.core.bodies.halt(agent)
        self.ledger.drop(agent, max(self.tick, 0), self.core.t, why)
        self._notify(agent, "dropped", why)
        self.scheduling.dropped(agent)

    def finish(self, reason: str = "complete") -> None:
        """End the run: account, publish the final frames and Done (with ``reason``)."""
        self.account(self.ledger.record)
        self._publish_obstacles(self.core.t, final=True)
        self.lifecycle.to(Phase.FINISHED)
        self._publish_spec()
        self.rejects.publish(self.bus)
        done = self.ledger.done(self.core.t, len(self.ticks), self.rejects.total)
        if reason != done.reason:
            done = msgspec.structs.replace(done, reason=reason)
        self.bus.publish(self.keys.done, codec.encode(done), self.core.t)

    # --- a tick --------------------------------------------------------------------
    def open_tick(self) -> None:
        """Publish the next tick: the tick (sensors, manifest) for the observers, the
        obstacle frame, and to each live robot its :class:`AgentTick` (readings,
        odometry, what its radio heard, what it perceives)."""
        self.tick += 1
        self._refused_at.clear()
        manifest = tuple(self.live)
        core = self.core
        t = core.t
        readings = core.readings()
        b = core.bodies
        positions = b.p.copy()
        air = self.radio.step(self.tick, t, positions, manifest)
        self.ledger.open_tick(self.tick, t, air, positions, manifest, len(readings))
        sensors = pack_readings(readings)
        self.bus.publish(self.keys.tick, codec.encode(Tick(tick=self.tick, t=t, live=manifest, sensors=sensors)),
                         t)  # for the observers
        seen = self._publish_obstacles(t)
        heard = HeardColumns(self.n, air.receiver, air.sender, air.seq, self.radio.stamp)
        keep_from = self.radio.oldest_in_flight(self.tick + 1)
        # The readings are the largest field and the same for every robot: base64 them once.
        readings_once = codec.encoded_once(sensors)
        p_now, v_now = b.p.tolist(), b.v.tolist()
        for i in self.live:
            senders, seqs, stamps, where = heard.of(i)
            pos, vel = (p_now[i][0], p_now[i][1]), (v_now[i][0], v_now[i][1])
            sees = seen[i] if seen else ()
            if self.keyed:  # the robot takes the beacons named from what Zenoh delivered
                msg = AgentTick(tick=self.tick, t=t, agent=i, position=pos, velocity=vel, sensors=readings_once,
                                expect=senders, expect_seq=seqs, keep_from=keep_from,
                                transmit=bool(air.transmitting[i]), obstacles=sees)
            else:
                msg = AgentTick(tick=self.tick, t=t, agent=i, position=pos, velocity=vel, sensors=readings_once,
                                heard_from=senders, heard_seq=seqs, heard_t=stamps, heard_position=where,
                                obstacles=sees)
            self.bus.publish(self._tick_keys[i], codec.encode(msg), t)

    def hold(self, *cmds: Command) -> None:
        """Hold each of ``cmds``' acceleration and spray from now on (zero-order hold; one
        command per agent)."""
        self.core.bodies.hold_many([c.agent for c in cmds], [c.acceleration for c in cmds], [c.spray for c in cmds])
        self.ledger.applied(*cmds)

    def account(self, rec: TickRecord | None) -> None:
        diag = self.ledger.close(rec, self.live)
        if diag is not None:
            self.bus.publish(self.keys.diag_comm, codec.encode(diag), diag.t)

    # --- outputs -------------------------------------------------------------------
    def _publish_obstacles(self, t: float, final: bool = False) -> list[tuple[ObstacleState, ...]]:
        """Publish ``plant/obstacles`` (states at t, safety since the last frame); return,
        per robot, the obstacles it perceives.

        Perception is delivered inside each robot's AgentTick rather than having agents
        subscribe to the frame: sensing is part of the simulated world (like the radio
        medium, :mod:`diffmas.plant.radio`), the plant knows the ground truth to cut at the
        sensing range, and one message per agent per tick keeps an agent's wake-ups at
        one per tick (docs/architecture.md, The lockstep protocol).  The frame itself is
        for the recorder and the metrics.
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
            forbidden_time=st.forbidden_time, contact_time=st.contact_time,
            unavoidable=self.ledger.take_unavoidable())), t)
        self.ledger.obstacle_frames += 1
        if final:
            return []
        mask = perceived(obstacles, t, core.bodies.p, core.params.sensing_range)
        return [tuple(states[k] for k in np.flatnonzero(row)) for row in mask]

    def status(self, chunk: Chunk) -> tuple[bytes, float | None]:
        """The encoded status of ``chunk`` and its simulated time (its last sample's; counted
        as published: send it with :meth:`send_status`)."""
        ledger = self.ledger
        ledger.samples += len(chunk.t)
        return codec.encode(Status(
            tick=max(self.tick, 0), t=tuple(chunk.t), P=tuple(chunk.P), traj_t=tuple(chunk.traj_t),
            positions=tuple(chunk.positions), sprayed=self.core.sprayed, overdose=self.core.overdose(),
            transmitted=ledger.tick_transmitted, heard=ledger.tick_heard)), (float(chunk.t[-1]) if len(chunk.t) else None)

    def send_status(self, status: tuple[bytes, float | None]) -> None:
        self.bus.publish(self.keys.status, *status)

    def publish_status(self, chunk: Chunk) -> None:
        self.send_status(self.status(chunk))

    def _publish_spec(self) -> None:
        if self.spec is not None:
            self.bus.publish(self.keys.scenario, codec.encode(msgspec.structs.replace(self.spec, t=self.core.t)),
                             self.core.t)
