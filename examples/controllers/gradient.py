"""A gradient climber: each robot climbs the pollutant's gradient and sprays where it reads most.

No Voronoi cell, no neighbours: the robot fits a plane to the readings of the sensors
within ``radius`` of it (least squares), accelerates up that slope — a = gain · ĝ − damping · v,
ĝ the unit gradient, plus a small exploration kick drawn from its own random stream — and
sprays ``spray_gain`` × the highest reading within ``radius``.

    [agents]
    controller = "examples.controllers.gradient:climber"
    controller_params = { gain = 0.6, damping = 1.5, radius = 0.12, spray_gain = 40.0, noise = 0.05 }

Units: lengths in domain lengths, accelerations in lengths/s², readings in ρ, spray in ρ/s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from diffmas.agents.controller import Action, Info, Observation

DEFAULTS = {"gain": 0.6, "damping": 1.5, "radius": 0.12, "spray_gain": 40.0, "noise": 0.05}


class GradientClimber:
    def __init__(self, params: dict[str, Any], info: Info) -> None:
        unknown = set(params) - set(DEFAULTS)
        if unknown:
            raise ValueError(f"unknown controller_params {sorted(unknown)}; known: {sorted(DEFAULTS)}")
        p = {**DEFAULTS, **params}
        self.gain, self.damping = float(p["gain"]), float(p["damping"])
        self.radius, self.spray_gain, self.noise = float(p["radius"]), float(p["spray_gain"]), float(p["noise"])
        if not self.radius > 0:
            raise ValueError(f"radius = {self.radius}: must be > 0")
        self.rng = info.rng

    def decide(self, obs: Observation) -> Action:
        d = obs.sensors - obs.position
        near = np.flatnonzero(d[:, 0] ** 2 + d[:, 1] ** 2 <= self.radius ** 2)
        kick = self.noise * self.rng.standard_normal(2)  # drawn every tick: the stream stays in step
        if len(near) < 3:
            return Action(accel=kick - self.damping * obs.velocity, spray=0.0)
        r = obs.readings[near]
        # readings ≈ c + g · (s − p): least squares over the nearby sensors
        design = np.column_stack([np.ones(len(near)), d[near]])
        coef = np.linalg.lstsq(design, r, rcond=None)[0]
        g = coef[1:]
        norm = float(np.hypot(*g))
        up = g / norm if norm > 1e-12 else np.zeros(2)
        best = int(near[np.argmax(r)])
        accel = self.gain * up - self.damping * obs.velocity + kick
        return Action(accel=accel, spray=self.spray_gain * max(float(r.max()), 0.0),
                      target=(float(obs.sensors[best, 0]), float(obs.sensors[best, 1])))


def climber(params: dict[str, Any], info: Info) -> GradientClimber:
    """The factory the scenario names: ``examples.controllers.gradient:climber``."""
    return GradientClimber(params, info)
