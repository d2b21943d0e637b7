"""The plant's pure core: field + sources + bodies + sensor mesh, stepped by index.

No clock and no I/O: simulated time is ``step * dt``; whoever drives the core says
how many steps to take.  Used by the plant node over Zenoh and in-process alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from diffmas.plant.bodies import Bodies
from diffmas.plant.field import Boundary, DiffusionField, Integrator
from diffmas.plant.grid import Grid
from diffmas.plant.obstacles import Obstacle, SafetyMonitor
from diffmas.world.seeds import stream


@dataclass(frozen=True)
class Source:
    """A point source of strength ``rate · exp(−decay · t)`` (ρ/s, nodal rate)."""

    x: float
    y: float
    rate: float
    decay: float


@dataclass(frozen=True)
class PlantParams:
    intervals: int = 30
    diffusivity: float = 0.01
    boundary: Boundary = "neumann"
    dt: float = 0.002
    integrator: Integrator = "rk4"
    sources: tuple[Source, ...] = (Source(0.75, 0.35, 20.0, 1.0),)
    clip_negative: bool = True
    noise_std: float = 0.0
    seed: int = 0
    traj_every: int = 5
    """Steps between trajectory samples."""
    obstacles: tuple[Obstacle, ...] = ()
    body_radius: float = 0.015
    """Robot disc radius for collisions, length."""
    forbidden: tuple[float, ...] = ()
    """Per obstacle: boundary distance of its forbidden zone (nan: none), length."""
    sensing_range: float = 0.3
    """Robots perceive obstacles whose boundary is within this distance, length."""


@dataclass
class Chunk:
    """What the plant computed over a stretch of steps."""

    t: list[float] = field(default_factory=list)
    P: list[float] = field(default_factory=list)
    traj_t: list[float] = field(default_factory=list)
    positions: list[tuple[tuple[float, float], ...]] = field(default_factory=list)


class PlantCore:
    """The simulated world.  ``step`` counts plant steps from 0 (t = step · dt)."""

    def __init__(self, params: PlantParams, initial_positions: np.ndarray) -> None:
        self.params = params
        self.grid = Grid(params.intervals)
        self.field = DiffusionField(self.grid, params.diffusivity, params.boundary, params.integrator)
        self.bodies = Bodies(initial_positions)
        self.step = 0
        self.sprayed = 0.0
        self._noise = stream(params.seed, "sensor-noise")
        src = [(self.grid.nearest(s.x, s.y), s.rate, s.decay) for s in params.sources]
        src = [s for s in src if s[0] >= 0]  # a source on a boundary node has no effect
        self._src_nodes = np.array([s[0] for s in src], dtype=np.int64)
        self._src_rate = np.array([s[1] for s in src])
        self._src_decay = np.array([s[2] for s in src])
        self._src_unique = len(set(self._src_nodes.tolist())) == len(self._src_nodes)
        forbidden = params.forbidden or (float("nan"),) * len(params.obstacles)
        self.safety = SafetyMonitor(params.obstacles, params.body_radius, np.array(forbidden),
                                    len(self.bodies)) if params.obstacles else None
        """Ground-truth collisions and clearances, every step (None: no obstacles)."""

    @property
    def t(self) -> float:
        """The simulated time now (s)."""
        return self.time_at(self.step)

    def time_at(self, step: int) -> float:
        """The simulated time (s) of plant step ``step``: exactly the float every message
        stamped at that step carries."""
        return step * self.params.dt

    def readings(self) -> np.ndarray:
        """(m²,) sensor readings now: ρ plus optional noise, clipped at 0 if set."""
        r = self.field.rho.ravel().copy()
        if self.params.noise_std > 0.0:
            r += self._noise.normal(0.0, self.params.noise_std, r.shape)
        if self.params.clip_negative:
            np.maximum(r, 0.0, out=r)
        return r

    def total_pollution(self) -> float:
        """P(t): the plain sum of the noise-free readings (no h²)."""
        rho = self.field.rho
        return float(np.maximum(rho, 0.0).sum() if self.params.clip_negative else rho.sum())

    def overdose(self) -> float:
        """Neutraliser without pollutant: −Σ min(ρ, 0) over the nodes (ρ units)."""
        return float(-np.minimum(self.field.rho, 0.0).sum())

    def _forcing(self) -> tuple[np.ndarray, Callable[[float], np.ndarray]]:
        base = np.zeros(self.grid.size)
        spraying = self.bodies.spray > 0.0
        if spraying.any():
            nodes = self.grid.nearest_many(self.bodies.p)
            ok = (nodes >= 0) & spraying
            # np.subtract.at: two robots on one node both count.
            np.subtract.at(base, nodes[ok], self.bodies.spray[ok])
            self.sprayed += float(self.bodies.spray[ok].sum()) * self.params.dt
        src_nodes, rate, decay = self._src_nodes, self._src_rate, self._src_decay
        unique = self._src_unique

        def forcing(t: float) -> np.ndarray:
            f = base.copy()
            if unique:
                f[src_nodes] += rate * np.exp(-decay * t)
            else:  # sources sharing a node both count
                np.add.at(f, src_nodes, rate * np.exp(-decay * t))
            return f

        return base, forcing

    def advance(self, steps: int, chunk: Chunk | None = None) -> Chunk:
        """Take ``steps`` plant steps; append P after each (and trajectory samples)."""
        chunk = chunk if chunk is not None else Chunk()
        dt = self.params.dt
        every = self.params.traj_every
        for _ in range(steps):
            _, forcing = self._forcing()
            self.field.step(self.t, dt, forcing)
            self.bodies.step(dt)
            self.step += 1
            t = self.t
            if self.safety is not None:
                self.safety.observe(t, self.bodies.p, dt)
            chunk.t.append(t)
            chunk.P.append(self.total_pollution())
            if self.step % every == 0:
                chunk.traj_t.append(t)
                chunk.positions.append(tuple(map(tuple, self.bodies.p.tolist())))
        return chunk

    def initial_chunk(self) -> Chunk:
        """The t = 0 sample of the series and trajectories."""
        return Chunk(
            t=[0.0],
            P=[self.total_pollution()],
            traj_t=[0.0],
            positions=[tuple(map(tuple, self.bodies.p.tolist()))],
        )


def steps_of(seconds: float, dt: float) -> int:
    """Whole plant steps in ``seconds`` (the scenario checks they are whole)."""
    return int(math.floor(seconds / dt + 0.5))
