"""The public building blocks of a controller (docs/controllers.md).

A controller is any object with ``decide(obs: Observation) -> Action``; a scenario names
the factory that builds one per robot (``agents.controller = "MODULE:CALLABLE"``), called
as ``CALLABLE(params: dict, info: Info)``.  Here, in one import:

- the interface: :class:`Observation` (what the robot knows each tick), :class:`Action`
  (what it decides), :class:`Controller` (the protocol), :class:`Info` (what the factory
  is told once: id, swarm size, control period, random stream, ``info.agents`` the
  scenario's resolved ``[agents]`` table read-only, ``info.law`` the built-in law's
  settings), :data:`ControllerFactory`, :class:`Neighbour`;
- :class:`Cvt`, the built-in CVT law built as a factory is, ``Cvt(params, info)``: name
  it (``agents.controller = "diffmas.controllers:Cvt"``: the built-in run, bit for bit),
  subclass it and override one step — :meth:`Cvt.cell` (the Voronoi cell, a
  :class:`Cell`), :meth:`Cvt.spray` (the spray rate), :meth:`Cvt.target` (the point it
  steers to), :meth:`Cvt.accel` (the held acceleration) — or wrap it (call
  ``Cvt.decide(obs)`` and change the Action);
- :class:`ControlParams` (``Cvt.params``: kp, kv, spray_gain, mobile, cell, ...).

``examples/controllers/near_boost.py`` changes one step of the built-in law in a few lines.
"""

from __future__ import annotations

from diffmas.agents.control import Cell, Cvt
from diffmas.agents.controller import Action, Controller, ControllerFactory, ControlParams, Info, Neighbour, Observation

__all__ = ["Action", "Cell", "ControlParams", "Controller", "ControllerFactory", "Cvt", "Info", "Neighbour",
           "Observation"]
