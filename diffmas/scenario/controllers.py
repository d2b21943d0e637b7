"""Which controller each robot of a scenario runs, and the check that every one can be built.

The scenario names them (``diffmas.agents.controller``, ``agents.controller_params`` and
``[[agents.overrides]]``); :func:`controller_specs` resolves them per robot,
:func:`agents_table` is the resolved ``[agents]`` table every controller is shown
(``info.agents``), :func:`controller_info` is what each is told, and :func:`check_controllers` builds
every robot's controller once, so that a name that does not import or a factory that
fails is bad input (exit 2) before any process starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Protocol

from diffmas.agents.controller import DOMAIN, Controller, ControllerLoadError, ControllerSpec, ControlParams, Info
from diffmas.plant.world import PlantParams
from diffmas.scenario.root import Scenario, ScenarioError, scenario_to_dict
from diffmas.world.seeds import stream


class Assembly(Protocol):
    """What these need of :class:`diffmas.runs.assembly.Assembly` (which imports this module)."""

    # Read-only properties: the Assembly is a frozen dataclass.
    @property
    def plant(self) -> PlantParams: ...

    @property
    def control(self) -> ControlParams: ...

    @property
    def controllers(self) -> tuple[ControllerSpec, ...]: ...

    @property
    def agents(self) -> Mapping[str, Any]: ...

    @property
    def n_agents(self) -> int: ...

    def controller(self, agent: int) -> Controller: ...


def controller_specs(s: Scenario) -> tuple[ControllerSpec, ...]:
    """Per robot id, its controller: its override's, else ``diffmas.agents.controller`` (None: built-in)."""
    a = s.agents
    base = ControllerSpec(a.controller, dict(a.controller_params or {}), "agents.controller")
    specs = [base] * s.n_agents
    for k, o in enumerate(a.overrides or ()):
        params = o.controller_params if o.controller_params is not None else a.controller_params
        spec = ControllerSpec(o.controller if o.controller is not None else a.controller, dict(params or {}),
                              f"agents.overrides[{k}].controller" if o.controller is not None else "agents.controller")
        for i in o.ids:
            specs[i] = spec
    return tuple(specs)


def agents_table(s: Scenario) -> dict[str, Any]:
    """The scenario's ``[agents]`` table, resolved (every default filled in; the unset one of
    grid / positions left out), as JSON data."""
    table: dict[str, Any] = scenario_to_dict(s)["agents"]
    return table


def read_only(data: Any) -> Any:
    """JSON data as a read-only view: tables as read-only mappings, arrays as tuples."""
    if isinstance(data, Mapping):
        return MappingProxyType({k: read_only(v) for k, v in data.items()})
    if isinstance(data, (list, tuple)):
        return tuple(read_only(v) for v in data)
    return data


def controller_info(a: Assembly, agent: int) -> Info:
    """What robot ``agent``'s controller is told when it is built (its random stream:
    ``stream(seed, "controller", agent)``; the ``[agents]`` table read-only; the built-in
    law's settings)."""
    return Info(id=agent, n_robots=a.n_agents, domain=DOMAIN, control_period=a.control.comm.period,
                body_radius=a.plant.body_radius, rng=stream(a.plant.seed, "controller", agent),
                mobile=a.control.mobile, avoidance=a.control.avoid, agents=read_only(a.agents), law=a.control)


def check_controllers(a: Assembly, file: str | None) -> None:
    """Build every robot's controller once; a spec that cannot be imported or called is a
    :class:`ScenarioError` naming ``file``, the key, the value and the error."""
    for i in range(a.n_agents):
        try:
            a.controller(i)
        except ControllerLoadError as exc:
            spec = a.controllers[i]
            raise ScenarioError(file, spec.key, spec.factory, f"{spec.key} = {spec.factory!r} (robot {i}): {exc}") \
                from None
