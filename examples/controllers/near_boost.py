"""The built-in CVT law, spraying ``boost`` times harder once the robot is within ``near`` of its target.

One step of :class:`diffmas.controllers.Cvt` changed — the spray rate; the cell, the
target and the acceleration are the built-in law's, from the scenario's ``[agents]``
settings:

    [agents]
    controller = "examples.controllers.near_boost:make"
    controller_params = { boost = 2.0, near = 0.05 }

Units: ``near`` in domain lengths; ``boost`` a factor on the spray rate (ρ/s).
"""

from __future__ import annotations

from typing import Any

from diffmas.controllers import Cell, Cvt, Info, Observation


class NearBoost(Cvt):
    defaults = {"boost": 2.0, "near": 0.05}

    def spray(self, obs: Observation, cell: Cell) -> float:
        tx, ty = self.target(obs, cell)
        dx, dy = tx - float(obs.position[0]), ty - float(obs.position[1])
        near = dx * dx + dy * dy <= float(self.options["near"]) ** 2
        return super().spray(obs, cell) * (float(self.options["boost"]) if near else 1.0)


def make(params: dict[str, Any], info: Info) -> NearBoost:
    """The factory the scenario names: ``examples.controllers.near_boost:make``."""
    return NearBoost(params, info)
