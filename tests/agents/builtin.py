"""The built-in law as the agent node runs it, for the agents' tests: one control tick of
:class:`diffmas.agents.control.CvtController` through :func:`diffmas.agents.controller.act` and the
plant-side layers (``agents.mobile``, avoidance) the node composes with it."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from diffmas.agents.avoidance import Sensed
from diffmas.agents.control import ControlParams, CvtController
from diffmas.agents.controller import Applied, Layers, Observation, act
from diffmas.agents.neighbours import SeekParams


def control_tick(params: ControlParams, sensors: np.ndarray, readings: np.ndarray, me: int, position: np.ndarray,
         velocity: np.ndarray, neighbour_ids: np.ndarray, neighbour_positions: np.ndarray,
         seek: SeekParams | None = None, obstacles: Sequence[Sensed] = ()) -> Applied:
    """What robot ``me`` sends the plant: sensors (M, 2) and readings (M,) are the mesh,
    position / velocity (2,) its state, neighbour_ids (K,) / neighbour_positions (K, 2) what it
    knows of others; ``seek`` the range-limited neighbour search (None: broadcast),
    ``obstacles`` what it perceives.  ``.action`` is the controller's own decision."""
    params = dataclasses.replace(params, comm=dataclasses.replace(params.comm, seek=seek))
    ids = np.asarray(neighbour_ids)
    obs = Observation(0.0, 0, me, np.asarray(position, dtype=float), np.asarray(velocity, dtype=float), sensors,
                      readings, ids, np.asarray(neighbour_positions, dtype=float).reshape(-1, 2),
                      np.zeros(len(ids)), tuple(obstacles))
    ctl = CvtController(params)
    return act(ctl, obs, Layers(mobile=params.mobile, avoid=ctl.avoid))
