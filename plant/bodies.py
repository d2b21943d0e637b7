"""The robots' bodies: double integrators under zero-order-hold commands.

Positions (N, 2) in domain units, velocities (N, 2) in units/s, held accelerations
(N, 2) in units/s² and spray rates (N,) in ρ/s.  Each step integrates the held
acceleration exactly (p += v dt + ½ a dt², v += a dt) and clamps p to Ω = [0, 1]².
"""

from __future__ import annotations

import numpy as np


class Bodies:
    def __init__(self, positions: np.ndarray) -> None:
        self.p = np.array(positions, dtype=float).reshape(-1, 2)
        self.v = np.zeros_like(self.p)
        self.a = np.zeros_like(self.p)
        self.spray = np.zeros(len(self.p))

    def __len__(self) -> int:
        return len(self.p)

    def hold(self, i: int, acceleration: tuple[float, float], spray: float) -> None:
        """Hold robot ``i``'s command until the next one (:meth:`hold_many` of one)."""
        self.hold_many([i], [acceleration], [spray])

    def hold_many(self, ids: list[int], accelerations: list[tuple[float, float]], sprays: list[float]) -> None:
        """Hold K robots' commands until their next ones (distinct ``ids``): K accelerations,
        K sprays.  The one way a command is held: a model that holds more than the
        acceleration and spray (diffmas.sensitivity's variants) overrides this alone."""
        if ids:
            self.a[ids] = accelerations
            self.spray[ids] = sprays

    def halt(self, i: int) -> None:
        """A dead robot stops where it is and sprays no more."""
        self.a[i] = 0.0
        self.v[i] = 0.0
        self.spray[i] = 0.0

    def step(self, dt: float) -> None:
        self.p += self.v * dt + (0.5 * dt * dt) * self.a
        self.v += self.a * dt
        np.clip(self.p, 0.0, 1.0, out=self.p)
