"""The diffusion field: dρ/dt = k ∇²ρ + point terms, on the interior nodes.

Pure numerics: no clock, no I/O.  ρ is an (m, m) float64 array (see :mod:`plant.grid`).
Boundary: ``"neumann"`` (the ghost node beyond the edge equals its interior
neighbour: zero flux, mass conserving) or ``"dirichlet"`` (ghost = 0).
"""

from __future__ import annotations

from typing import Callable, Literal

import numpy as np

from .grid import Grid

Boundary = Literal["neumann", "dirichlet"]
Integrator = Literal["euler", "rk4"]
Forcing = Callable[[float], np.ndarray]
"""t (s) → (m²,) nodal rates (ρ/s) added to dρ/dt."""


def laplacian(u: np.ndarray, h: float, boundary: Boundary, out: np.ndarray | None = None) -> np.ndarray:
    """5-point Laplacian of an (m, m) array with ghost nodes per ``boundary``."""
    lap = np.multiply(u, -4.0, out=out)
    lap[1:, :] += u[:-1, :]
    lap[:-1, :] += u[1:, :]
    lap[:, 1:] += u[:, :-1]
    lap[:, :-1] += u[:, 1:]
    if boundary == "neumann":
        lap[0, :] += u[0, :]
        lap[-1, :] += u[-1, :]
        lap[:, 0] += u[:, 0]
        lap[:, -1] += u[:, -1]
    lap *= 1.0 / (h * h)
    return lap


class DiffusionField:
    """ρ on the interior nodes, advanced by explicit Euler or classic RK4.

    The Laplacian is array slicing, not a scipy.sparse mat-vec: the mat-vec is 2×
    faster per call, but importing scipy.sparse costs a 4×4 run more start-up time
    than it saves over 10,000 calls.
    """

    def __init__(self, grid: Grid, diffusivity: float, boundary: Boundary, integrator: Integrator) -> None:
        self.grid = grid
        self.k = diffusivity
        self.boundary: Boundary = boundary
        self.integrator: Integrator = integrator
        self.rho = np.zeros((grid.m, grid.m))

    def rate(self, u: np.ndarray, t: float, forcing: Forcing) -> np.ndarray:
        """dρ/dt at state ``u`` (m, m) and time ``t`` (a new (m, m) array)."""
        d = laplacian(u, self.grid.h, self.boundary, out=np.empty_like(u))
        d *= self.k
        d += forcing(t).reshape(u.shape)
        return d

    def step(self, t: float, dt: float, forcing: Forcing) -> None:
        """Advance ρ from ``t`` to ``t + dt`` (s)."""
        u = self.rho
        if self.integrator == "euler":
            u += dt * self.rate(u, t, forcing)
            return
        k1 = self.rate(u, t, forcing)
        k2 = self.rate(u + (0.5 * dt) * k1, t + 0.5 * dt, forcing)
        k3 = self.rate(u + (0.5 * dt) * k2, t + 0.5 * dt, forcing)
        k4 = self.rate(u + dt * k3, t + dt, forcing)
        u += (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
