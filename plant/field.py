"""The diffusion field: dρ/dt = k ∇²ρ + point terms, on the interior nodes.

Pure numerics: no clock, no I/O.  ρ is an (m, m) float64 array (see :mod:`diffmas.plant.grid`).
Boundary: ``"neumann"`` (the ghost node beyond the edge equals its interior
neighbour: zero flux, mass conserving) or ``"dirichlet"`` (ghost = 0).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from diffmas.plant.grid import Grid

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


MATMUL_MAX_M = 60
"""Largest side (interior nodes) for which the Laplacian is taken as two matrix products:
below it the products beat the slice stencil of :func:`laplacian`; beyond it their O(m³)
cost loses to the stencil's O(m²) (``bench/bench_cores.py`` times both at m = 29)."""


def second_difference(m: int, boundary: Boundary) -> np.ndarray:
    """The (m, m) 1-D second difference with the ghost rule of ``boundary`` (no 1/h²).

    The 5-point Laplacian is its Kronecker sum: ∇²u = (D u + u D) / h² for an (m, m) u
    (D is symmetric), with the same ghost nodes as :func:`laplacian`: a Neumann ghost
    equals its interior neighbour (+1 on the first and last diagonal entries), a
    Dirichlet ghost is 0.
    """
    d = np.diag(np.full(m, -2.0))
    if m > 1:
        i = np.arange(m - 1)
        d[i, i + 1] = d[i + 1, i] = 1.0
    if boundary == "neumann":
        d[0, 0] += 1.0
        d[-1, -1] += 1.0
    return d


class DiffusionField:
    """ρ on the interior nodes, advanced by explicit Euler or classic RK4.

    Up to :data:`MATMUL_MAX_M` nodes a side, k∇²ρ is two small BLAS products with the
    scaled 1-D operator K = k D / h² (:func:`second_difference`), cheaper at the paper's
    29 × 29 than the ten slice operations of :func:`laplacian` per stage
    (``bench/bench_cores.py``), which is what larger grids use (and what the results
    equal to rounding: ~4e-16 relative).  ``k`` and the boundary are
    fixed at construction.  A non-finite value spreads along its whole row and column in
    one step through the products (0 × inf), where the stencil reaches only neighbours: a
    diverging run's symptom either way.  Not a scipy.sparse mat-vec: importing
    scipy.sparse costs a 4×4 run more start-up time than it saves.
    """

    def __init__(self, grid: Grid, diffusivity: float, boundary: Boundary, integrator: Integrator) -> None:
        self.grid = grid
        self.k = diffusivity
        self.boundary: Boundary = boundary
        self.integrator: Integrator = integrator
        self.rho = np.zeros((grid.m, grid.m))
        self._op = (diffusivity / (grid.h * grid.h)) * second_difference(grid.m, boundary) \
            if grid.m <= MATMUL_MAX_M else None
        """K = k D / h² (m, m), or None: the slices of :func:`laplacian`."""

    def rate(self, u: np.ndarray, t: float, forcing: Forcing) -> np.ndarray:
        """dρ/dt at state ``u`` (m, m) and time ``t`` (a new (m, m) array)."""
        op = self._op
        if op is not None:
            d = op @ u
            d += u @ op
        else:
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
