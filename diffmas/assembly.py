"""From a validated scenario to the parameters of each node (pure; no I/O)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.control import ControlParams
from plant.grid import Grid
from bus.keys import Keys
from bus.transport import Bus
from plant.node import PlantNode, Schedule
from plant.world import PlantParams, Source, steps_of

from .scenario import Scenario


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

    @property
    def n_agents(self) -> int:
        return len(self.positions)

    def plant_node(self, bus: Bus, keys: Keys, expect: set[str] | None = None) -> PlantNode:
        """The plant node of this run on ``bus``."""
        return PlantNode(bus, keys, self.plant, self.positions, self.schedule, self.barrier_timeout, expect,
                         realtime=self.realtime, rate=self.rate)


def assemble(s: Scenario) -> Assembly:
    dt = s.plant.dt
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
    )
    control = ControlParams(
        kp=s.agents.kp,
        kv=s.agents.kv,
        spray_gain=s.agents.spray_gain,
        mobile=s.agents.mobile,
        cell=s.agents.cell,
        intervals=s.plant.intervals,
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
    )
