"""Controllers built on diffmas.controllers, in in-process runs: ``Cvt`` named as the
controller is the built-in run exactly, the example that changes one step of it
(examples/controllers/near_boost.py) differs as that step says, and a factory reads the
scenario's ``[agents]`` settings from ``info.agents`` (and the built-in law's from ``info.law``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from diffmas.controllers import Cvt, Info
from diffmas.runs.assembly import assemble
from diffmas.runs.collector import RunResult
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.controllers import check_controllers, controller_info
from diffmas.scenario.root import ScenarioError, load_scenario
from tests.runcache import inprocess

SCENARIO = "scenarios/paper/grouping-2x2-mobile.toml"
SHORT = ["duration=1.0"]


def run(*overrides: str) -> RunResult:
    return run_inprocess(assemble(load_scenario(SCENARIO, [*SHORT, *overrides])))


def builtin(*overrides: str) -> RunResult:
    return inprocess(load_scenario(SCENARIO, [*SHORT, *overrides]))


def same(a: RunResult, b: RunResult) -> bool:
    return (a.t, a.P, a.traj_t, a.positions, a.sprayed, a.overdose) == (b.t, b.P, b.traj_t, b.positions, b.sprayed,
                                                                        b.overdose)


def half_kp(params: dict[str, Any], info: Info) -> Cvt:
    """A factory that reads [agents]: the built-in law at half the scenario's kp."""
    assert info.law is not None
    return Cvt(params, dataclasses.replace(info, law=dataclasses.replace(info.law, kp=info.agents["kp"] / 2)))


def test_cvt_named_as_the_controller_is_the_builtin_run_exactly():
    assert same(run('agents.controller="diffmas.controllers:Cvt"'), builtin())


def test_the_example_changes_the_spray_and_what_follows_from_it():
    base = builtin()
    start, period = 0.4, 0.2  # agents.start_time, agents.control_period of the scenario
    boosted = run('agents.controller="examples.controllers.near_boost:make"',
                  "agents.controller_params={boost = 2.0, near = 2.0}")  # every robot near: twice the spray
    assert boosted.t == base.t and boosted.traj_t == base.traj_t
    # the first commands accelerate as the built-in's do: the same paths until the next tick
    held = [k for k, t in enumerate(base.traj_t) if t <= start + period + 1e-9]
    diverged = [k for k, t in enumerate(base.traj_t) if t > start + period + 0.05]
    assert all(boosted.positions[k] == base.positions[k] for k in held)
    assert any(boosted.positions[k] != base.positions[k] for k in diverged)
    # before the start nothing sprays; after it, twice the spray leaves less pollution
    before = [k for k, t in enumerate(base.t) if t <= start + 1e-9]
    after = [k for k, t in enumerate(base.t) if t > start + 0.1]
    assert all(boosted.P[k] == base.P[k] for k in before)
    assert all(boosted.P[k] < base.P[k] for k in after)
    assert boosted.sprayed > base.sprayed
    # no robot within near = 0 of its target with readings to spray: the built-in run
    assert same(run('agents.controller="examples.controllers.near_boost:make"', "agents.controller_params={near = 0.0}"),
                base)


def test_a_factory_reads_the_scenarios_agents_settings():
    s = load_scenario(SCENARIO, [*SHORT, "agents.kp=4.5", 'agents.controller="tests.diffmas.test_api_controllers:half_kp"'])
    a = assemble(s)
    ctl = a.controller(2)
    assert isinstance(ctl, Cvt) and ctl.info is not None
    seen = ctl.info.agents
    assert seen["kp"] == 4.5 and ctl.params.kp == 2.25
    assert (seen["kv"], seen["spray_gain"], seen["control_period"], seen["start_time"], seen["mobile"], seen["grid"]) == (
        s.agents.kv, s.agents.spray_gain, s.agents.control_period, s.agents.start_time, s.agents.mobile, 2)
    assert seen["controller"] == "tests.diffmas.test_api_controllers:half_kp" and "positions" not in seen
    with pytest.raises(TypeError):
        seen["kp"] = 1.0
    # what every factory is shown: the law's settings as the built-in run resolves them
    shown = controller_info(a, 2)
    assert shown.law == a.control and a.control.kp == 4.5 and shown.agents == seen
    # in a run: the built-in law at kp = 2.25, exactly
    assert same(run_inprocess(a), builtin("agents.kp=2.25"))


def test_nested_agents_tables_are_read_only_too():
    a = assemble(load_scenario(SCENARIO, [*SHORT, 'agents.controller="diffmas.controllers:Cvt"',
                                          "agents.positions=[[0.2, 0.3], [0.7, 0.6]]",
                                          "agents.overrides=[{ids=[1], controller_params={}}]"]))
    info = a.controller(0).info
    assert info.agents["positions"] == ((0.2, 0.3), (0.7, 0.6)) and "grid" not in info.agents
    override = info.agents["overrides"][0]
    assert override["ids"] == (1,)
    with pytest.raises(TypeError):
        override["ids"] = (0,)


def test_unknown_controller_params_of_cvt_are_bad_input():
    s = load_scenario(SCENARIO, [*SHORT, 'agents.controller="examples.controllers.near_boost:make"',
                                 "agents.controller_params={boots = 2.0}"])
    with pytest.raises(ScenarioError, match=r"unknown controller_params \['boots'\]; known: \['boost', 'near'\]"):
        check_controllers(assemble(s), SCENARIO)
