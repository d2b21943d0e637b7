"""diffmas: a distributed simulator of mobile actuator robots that neutralise a diffusing
pollutant, guided by centroidal Voronoi tessellations, over Eclipse Zenoh, recorded to MCAP.

One import package. Its rooms (docs/architecture.md, Packages):

- the cores, each a top-level folder of the repository: :mod:`diffmas.world` (geometry),
  :mod:`diffmas.bus` (messages, keys, codec, buses), :mod:`diffmas.plant`,
  :mod:`diffmas.agents`, :mod:`diffmas.recorder`, :mod:`diffmas.view`;
- the application: :mod:`diffmas.scenario` (configuration), :mod:`diffmas.runs` (one run),
  :mod:`diffmas.report` (metrics, plots), :mod:`diffmas.execute` (a run request carried
  out), :mod:`diffmas.sweeps`, :mod:`diffmas.cli` (the verbs), :mod:`diffmas.exits`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from diffmas.api import RunError, RunResult, SweepResult, load_scenario, run, sweep
    from diffmas.recording import Recording
    from diffmas.scenario.root import Scenario, ScenarioError

_PUBLIC = {
    "load_scenario": "diffmas.api", "run": "diffmas.api", "sweep": "diffmas.api", "RunResult": "diffmas.api",
    "SweepResult": "diffmas.api", "RunError": "diffmas.api", "Scenario": "diffmas.scenario.root",
    "ScenarioError": "diffmas.scenario.root", "Recording": "diffmas.recording",
}
"""The public names (docs/python.md, a contract) → the module that defines each, imported
on first use: ``import diffmas`` stays light (no zenoh, scipy or matplotlib)."""

__all__ = ["Recording", "RunError", "RunResult", "Scenario", "ScenarioError", "SweepResult", "load_scenario", "run",
           "sweep"]


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'diffmas' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
