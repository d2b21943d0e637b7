"""Hold position, spray a constant rate: each robot stays where it started and sprays ``rate``.

A PD hold on the robot's first observed position p₀ — a = −kp (p − p₀) − kv v (zero
while it sits there) — and a constant spray, whatever the readings: the open-loop
baseline a feedback law has to beat.

    [agents]
    controller = "examples.controllers.hold:hold"
    controller_params = { rate = 2.0, kp = 3.0, kv = 2.0 }

Units: spray in ρ/s, kp in 1/s², kv in 1/s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from diffmas.agents.controller import Action, Info, Observation

DEFAULTS = {"rate": 2.0, "kp": 3.0, "kv": 2.0}


class Hold:
    def __init__(self, params: dict[str, Any], info: Info) -> None:
        unknown = set(params) - set(DEFAULTS)
        if unknown:
            raise ValueError(f"unknown controller_params {sorted(unknown)}; known: {sorted(DEFAULTS)}")
        p = {**DEFAULTS, **params}
        self.rate, self.kp, self.kv = float(p["rate"]), float(p["kp"]), float(p["kv"])
        if not self.rate >= 0:
            raise ValueError(f"rate = {self.rate}: must be >= 0")
        self.home: np.ndarray | None = None

    def decide(self, obs: Observation) -> Action:
        if self.home is None:
            self.home = np.array(obs.position, dtype=float)
        accel = -self.kp * (obs.position - self.home) - self.kv * obs.velocity
        return Action(accel=accel, spray=self.rate, target=(float(self.home[0]), float(self.home[1])))


def hold(params: dict[str, Any], info: Info) -> Hold:
    """The factory the scenario names: ``examples.controllers.hold:hold``."""
    return Hold(params, info)
