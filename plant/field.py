"""The diffusion field: dρ/dt = k ∇²ρ + point terms, on the interior nodes.

Pure numerics: no clock, no I/O.  ρ is an (m, m) float64 array (see :mod:`plant.grid`).
Boundary: ``"neumann"`` (the ghost node beyond the edge equals its interior
neighbour: zero flux, mass conserving) or ``"dirichlet"`` (ghost = 0).
"""

from __future__ import annotations

from typing import Callable, Literal

import numpy as np
import scipy.sparse as sp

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


def laplacian_matrix(m: int, h: float, boundary: Boundary) -> sp.csr_matrix:
    """The (m², m²) sparse matrix of :func:`laplacian` on the flat (C-order) state."""
    main = np.full(m, -2.0)
    if boundary == "neumann":
        main[0] = main[-1] = -1.0  # the ghost node equals its interior neighbour
    d1 = sp.diags([np.ones(m - 1), main, np.ones(m - 1)], [-1, 0, 1], shape=(m, m))
    eye = sp.identity(m)
    return (sp.kron(d1, eye) + sp.kron(eye, d1)).tocsr() * (1.0 / (h * h))


class DiffusionField:
    """ρ on the interior nodes, advanced by explicit Euler or classic RK4.

    The Laplacian is applied as a precomputed sparse matrix (k ∇² as one CSR
    mat-vec: ~3× faster than array slicing on the 29 × 29 grid).
    """

    def __init__(self, grid: Grid, diffusivity: float, boundary: Boundary, integrator: Integrator) -> None:
        self.grid = grid
        self.k = diffusivity
        self.boundary: Boundary = boundary
        self.integrator: Integrator = integrator
        self.rho = np.zeros((grid.m, grid.m))
        self._L = (laplacian_matrix(grid.m, grid.h, boundary) * diffusivity).tocsr()

    def rate(self, u: np.ndarray, t: float, forcing: Forcing) -> np.ndarray:
        """dρ/dt at state ``u`` (m, m) and time ``t`` (a new (m, m) array)."""
        d = self._L @ u.ravel()
        d += forcing(t)
        return d.reshape(u.shape)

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
