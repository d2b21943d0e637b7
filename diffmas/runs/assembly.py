"""From a validated scenario to the parameters of each node (pure; no I/O)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from diffmas.agents.avoidance import AvoidParams, threshold_distance
from diffmas.agents.beacon_link import KeyedParams
from diffmas.agents.control import CommParams, ControlParams, CvtController
from diffmas.agents.controller import Controller, ControllerSpec, build, load_factory
from diffmas.agents.neighbours import SeekParams
from diffmas.agents.node import AgentNode
from diffmas.bus.keys import Keys
from diffmas.bus.messages import RunSpec
from diffmas.bus.transport import Bus
from diffmas.plant.grid import Grid
from diffmas.plant.node import PlantNode, Schedule
from diffmas.plant.obstacles import Motion, Obstacle, Shape, chamfered_rectangle, circle, polygon, rectangle
from diffmas.plant.world import PlantParams, Source, steps_of
from diffmas.scenario.controllers import agents_table, controller_info, controller_specs
from diffmas.scenario.root import LossConfig, ObstacleConfig, Scenario
from diffmas.world.radio_channel import Blackout, ChannelConfig, Link, LinkOverride, Loss


@dataclass(frozen=True)
class Kill:
    """Fault: SIGKILL agent ``agent``'s process once the plant reports t >= ``at`` (s)."""

    agent: int
    at: float


@dataclass(frozen=True)
class Assembly:
    """Everything the nodes of one run are built from."""

    plant: PlantParams
    control: ControlParams
    schedule: Schedule
    positions: np.ndarray
    """(N, 2) initial robot positions."""
    sensors_xy: np.ndarray
    """(M, 2) sensor coordinates."""
    barrier_timeout: float
    realtime: bool = False
    rate: float = 1.0
    """Realtime only: simulated seconds per wall second."""
    channel: ChannelConfig = ChannelConfig()
    """The beacon channel (the plant's radio medium)."""
    diagnostics: bool = True
    kills: tuple[Kill, ...] = ()
    controllers: tuple[ControllerSpec, ...] = ()
    """Per robot id, the controller it runs (empty: every robot the built-in law)."""
    agents: Mapping[str, Any] = field(default_factory=dict)
    """The scenario's resolved ``[agents]`` table as JSON data: what every controller's
    factory is shown, read-only, as ``info.agents``."""

    @property
    def n_agents(self) -> int:
        return len(self.positions)

    def plant_node(self, bus: Bus, keys: Keys, expect: set[str] | None = None,
                   spec: RunSpec | None = None) -> PlantNode:
        """The plant node of this run on ``bus`` (``spec``: what it tells recorders)."""
        return PlantNode(bus, keys, self.plant, self.positions, self.schedule, self.barrier_timeout, expect,
                         realtime=self.realtime, rate=self.rate, channel=self.channel,
                         diagnostics=self.diagnostics, keyed=self.control.comm.keyed is not None, spec=spec)

    def agent_node(self, bus: Bus, keys: Keys, agent: int) -> AgentNode:
        """Agent ``agent``'s node of this run on ``bus``."""
        x, y = self.positions[agent]
        return AgentNode(bus, keys, agent, self.control, self.sensors_xy, start=(float(x), float(y)),
                         controller=self.controller(agent))

    def controller(self, agent: int) -> Controller:
        """Robot ``agent``'s controller, built (:class:`diffmas.agents.controller.ControllerLoadError`
        if its factory cannot be imported or called)."""
        spec = self.controllers[agent] if self.controllers else ControllerSpec()
        info = controller_info(self, agent)
        if spec.factory is None:
            return CvtController(self.control, info)
        return build(load_factory(spec.factory), spec, info)


def loss_model(c: LossConfig) -> Loss:
    return Loss(model=c.model, p=c.p, p_gb=c.p_gb, p_bg=c.p_bg, loss_good=c.loss_good, loss_bad=c.loss_bad)


def channels(s: Scenario) -> tuple[ChannelConfig, ChannelConfig]:
    """(beacon channel, sensor-sample channel) of a scenario."""
    comm = s.comm
    blackouts = tuple(Blackout(b.agent, b.start, b.end) for b in s.faults.blackout)
    beacons = ChannelConfig(
        seed=s.seed,
        default=Link(loss_model(comm.loss), comm.latency, comm.jitter),
        overrides=tuple(LinkOverride(o.sender, o.receiver, loss_model(o.loss) if o.loss is not None else None,
                                     o.latency, o.jitter) for o in comm.links),
        range=comm.range if comm.mode == "range" else None,
        blackouts=blackouts,
    )
    sens = comm.sensors
    samples = ChannelConfig(seed=s.seed, default=Link(loss_model(sens.loss), sens.latency, sens.jitter),
                            blackouts=blackouts)
    return beacons, samples


def shape_of(o: ObstacleConfig) -> Shape:
    if o.shape == "circle":
        return circle(o.radius)
    if o.shape == "rectangle":
        return rectangle(*o.size)  # type: ignore[misc]
    if o.shape == "chamfered":
        return chamfered_rectangle(o.size[0], o.size[1], o.chamfer)  # type: ignore[index]
    return polygon(np.array(o.vertices, dtype=float))


def obstacles_of(s: Scenario) -> tuple[Obstacle, ...]:
    """The scenario's [[obstacles]] as world objects (ids in file order)."""
    out = []
    for i, o in enumerate(s.obstacles):
        path = np.array([o.position, *o.waypoints], dtype=float).reshape(-1, 2)
        motion = Motion(path=path, velocity=o.velocity or (0.0, 0.0), speed=o.speed, loop=o.loop, start=o.start)
        out.append(Obstacle(ident=i, shape=shape_of(o), motion=motion, angle=o.angle, risk=o.risk))
    return tuple(out)


def avoid_params(s: Scenario) -> AvoidParams:
    """[avoidance] in the units of the core (r_min, r_max from grid spacings to lengths)."""
    a, h = s.avoidance, s.plant.h
    return AvoidParams(enabled=a.enabled and bool(s.obstacles), body_radius=s.agents.body_radius, a_max=a.a_max,
                       rho0=a.rho0, eta=a.eta, r_min=a.r_min * h, r_max=a.r_max * h, threshold=a.threshold,
                       danger_gain=a.danger_gain, margin=a.margin, keep_clear=a.keep_clear,
                       sensing_range=a.sensing_range, lookahead=a.lookahead)


def forbidden_zones(obstacles: tuple[Obstacle, ...], av: AvoidParams) -> tuple[float, ...]:
    """Per obstacle, the boundary distance of its forbidden zone (nan for a moving one)."""
    return tuple(float("nan") if o.motion.moves else threshold_distance(o.risk, av.threshold, av.r_min, av.r_max)
                 for o in obstacles)


def assemble(s: Scenario) -> Assembly:
    dt = s.plant.dt
    obstacles = obstacles_of(s)
    av = avoid_params(s)
    plant = PlantParams(
        intervals=s.plant.intervals,
        diffusivity=s.plant.diffusivity,
        boundary=s.plant.boundary,
        dt=dt,
        integrator=s.plant.integrator,
        sources=tuple(Source(src.position[0], src.position[1], src.rate, src.decay) for src in s.plant.sources),
        clip_negative=s.sensors.clip_negative,
        noise_std=s.sensors.noise_std,
        seed=s.seed,
        # Trajectories every 0.01 s (every step if the step is longer).
        traj_every=max(1, steps_of(0.01, dt)),
        obstacles=obstacles,
        body_radius=s.agents.body_radius,
        forbidden=forbidden_zones(obstacles, av),
        sensing_range=s.avoidance.sensing_range,
    )
    beacons, samples = channels(s)
    comm = s.comm
    control = ControlParams(
        kp=s.agents.kp,
        kv=s.agents.kv,
        spray_gain=s.agents.spray_gain,
        mobile=s.agents.mobile,
        cell=s.agents.cell,
        intervals=s.plant.intervals,
        comm=CommParams(
            seek=SeekParams(comm.search_start, comm.search_step, comm.range) if comm.mode == "range" else None,
            expiry=comm.expiry,
            samples=None if samples.ideal else samples,
            period=s.agents.control_period,
            keyed=KeyedParams(cell=comm.beacon_cell, reach=comm.range if comm.mode == "range" else None,
                              margin=comm.beacon_cell, wait=comm.beacon_wait) if comm.beacons == "keyed" else None,
        ),
        avoid=av if av.enabled else None,
    )
    schedule = Schedule(
        steps=steps_of(s.duration, dt),
        start=steps_of(s.agents.start_time, dt),
        period=steps_of(s.agents.control_period, dt),
    )
    return Assembly(
        plant=plant,
        control=control,
        schedule=schedule,
        positions=np.array(s.initial_positions, dtype=float).reshape(-1, 2),
        sensors_xy=Grid(s.plant.intervals).nodes,
        barrier_timeout=s.clock.barrier_timeout,
        realtime=s.clock.mode == "realtime",
        rate=s.clock.rate,
        channel=beacons,
        diagnostics=comm.diagnostics,
        kills=tuple(sorted((Kill(k.agent, k.at) for k in s.faults.kill), key=lambda k: (k.at, k.agent))),
        controllers=controller_specs(s),
        agents=agents_table(s),
    )
