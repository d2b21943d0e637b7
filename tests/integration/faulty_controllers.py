"""Controllers that misbehave on purpose at one tick (for the bad-input tests).

``agents.controller = "tests.integration.faulty_controllers:make"`` with
``controller_params = {how = "...", tick = K}``: until tick K the robot holds still and
sprays 1; at tick K it raises (``raise``), returns a NaN accel (``nan``), a negative spray
(``negative``), something that is not an Action (``type``), or takes ``sleep`` wall
seconds first (``slow``) and then answers as before.
"""

from __future__ import annotations

import time
from typing import Any

from diffmas.agents.controller import Action, Info, Observation


class Faulty:
    def __init__(self, params: dict[str, Any], info: Info) -> None:
        self.how, self.tick, self.sleep = params["how"], int(params.get("tick", 2)), float(params.get("sleep", 0.0))

    def decide(self, obs: Observation) -> Any:
        if obs.tick == self.tick:
            if self.how == "raise":
                raise ZeroDivisionError("the controller divided by zero on purpose")
            if self.how == "nan":
                return Action(accel=(float("nan"), 0.0), spray=1.0)
            if self.how == "negative":
                return Action(accel=(0.0, 0.0), spray=-2.5)
            if self.how == "type":
                return {"accel": (0.0, 0.0), "spray": 1.0}
            if self.how == "slow":
                time.sleep(self.sleep)
        return Action(accel=(0.0, 0.0), spray=1.0)


def make(params: dict[str, Any], info: Info) -> Faulty:
    return Faulty(params, info)


NOT_CALLABLE = 42
"""For the test of a name that is not callable."""


def broken(params: dict[str, Any], info: Info) -> Faulty:
    raise RuntimeError("this factory fails on purpose")
