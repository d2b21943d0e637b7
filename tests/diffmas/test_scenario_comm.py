"""[comm] and [faults] in the strict scenario loader; the scenarios/comm files."""

from __future__ import annotations

import msgspec
import pytest

from diffmas.runs.assembly import assemble
from diffmas.scenario.root import FaultsConfig, KillConfig, ScenarioError, load_scenario, scenario_from_dict, scenario_to_dict
from tests.helpers import PAPER, ROOT

COMM = ROOT / "scenarios" / "comm"
BASE = {"name": "t", "agents": {"grid": 4}}


def bad(**sections) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({**BASE, **sections}, "x.toml")
    return info.value


def test_defaults_are_ideal_broadcast_and_no_faults():
    s = scenario_from_dict(BASE, "d")
    assert s.comm.mode == "broadcast" and s.comm.loss.model == "none" and s.comm.latency == 0.0
    assert s.faults.kill == () and s.faults.blackout == ()
    a = assemble(s)
    assert a.channel.ideal and a.control.comm.seek is None and a.control.comm.samples is None and a.kills == ()


SWEEPS = sorted(COMM.glob("*-sweep.toml"))
"""The sweep files of scenarios/comm (planned by test_loss_sweep_file_plans_with_the_sweep_verb)."""


@pytest.mark.parametrize("path", sorted(set(COMM.glob("*.toml")) - set(SWEEPS)), ids=lambda p: p.stem)
def test_comm_scenarios_load_and_round_trip(path):
    s = load_scenario(path)
    assert scenario_from_dict(scenario_to_dict(s), "rt") == s
    assemble(s)


@pytest.mark.parametrize("sections,key,words", [
    ({"comm": {"loss": {"model": "bernoulli", "p": 1.3}}}, "comm.loss.p", ["1.3", "[0, 1]", "probability"]),
    ({"comm": {"range": 0.0}}, "comm.range", ["> 0", "length"]),
    ({"comm": {"expiry": -1.0}}, "comm.expiry", ["> 0", "(s)"]),
    ({"comm": {"latency": -0.1}}, "comm.latency", [">= 0", "(s)"]),
    ({"comm": {"mode": "mesh"}}, "comm.mode", ['"broadcast"', '"range"']),
    ({"comm": {"loss": {"model": "gilbert"}}}, "comm.loss.model", ['"gilbert-elliott"']),
    ({"comm": {"sensors": {"loss": {"p_bg": 2.0}}}}, "comm.sensors.loss.p_bg", ["2.0", "[0, 1]"]),
    ({"comm": {"links": [{"sender": 16}]}}, "comm.links[0].sender", ["16", "0..15", "n_agents = 16"]),
    ({"comm": {"links": [{"sender": 2, "receiver": 2}]}}, "comm.links[0].receiver", ["own beacon"]),
    ({"comm": {"links": [{"jitter": -1.0}]}}, "comm.links[0].jitter", [">= 0", "(s)"]),
    ({"faults": {"kill": [{"agent": 20, "at": 1.0}]}}, "faults.kill[0].agent", ["20", "0..15"]),
    ({"faults": {"kill": [{"agent": 2, "at": 5.0}]}}, "faults.kill[0].at", ["< duration = 5 s"]),
    ({"faults": {"kill": [{"agent": 2, "at": 1.0001}]}}, "faults.kill[0].at", ["plant.dt"]),
    ({"faults": {"kill": [{"agent": 2, "at": 1.0}, {"agent": 2, "at": 2.0}]}}, "faults.kill[1].agent",
     ["already killed"]),
    ({"faults": {"kill": [{"agent": 2}]}}, "faults.kill[0].at", ["required", "(s)"]),
    ({"faults": {"blackout": [{"agent": 1, "start": 2.0, "end": 2.0}]}}, "faults.blackout[0].end",
     ["> faults.blackout[0].start = 2 s"]),
    ({"faults": {"blackout": [{"agent": 99, "start": 0.0, "end": 1.0}]}}, "faults.blackout[0].agent", ["99"]),
])
def test_bad_values_name_key_value_and_unit(sections, key, words):
    err = bad(**sections)
    assert err.key == key and err.file == "x.toml"
    for w in words:
        assert w in str(err), (w, str(err))


@pytest.mark.parametrize("sections,key,suggestion", [
    ({"comm": {"rnage": 0.3}}, "comm.rnage", "comm.range"),
    ({"comm": {"loss": {"modle": "none"}}}, "comm.loss.modle", "comm.loss.model"),
    ({"faults": {"kil": []}}, "faults.kil", "faults.kill"),
    ({"faults": {"blackout": [{"agent": 1, "start": 0.0, "ends": 1.0}]}}, "faults.blackout[0].ends",
     "faults.blackout[0].end"),
])
def test_unknown_keys_suggest_the_nearest(sections, key, suggestion):
    err = bad(**sections)
    assert err.key == key and f"did you mean {suggestion}?" in str(err)


def test_set_overrides_reach_comm_and_faults():
    s = load_scenario(PAPER / "grouping-4x4-mobile.toml",
                      ["comm.loss.model=bernoulli", "comm.loss.p=0.25", "comm.mode=range", "comm.range=0.3",
                       "faults.kill=[{agent=3, at=2.0}]", "faults.blackout=[{agent=1, start=1.0, end=1.4}]"])
    a = assemble(s)
    assert a.channel.default.loss.p == 0.25 and a.channel.range == 0.3
    assert a.control.comm.seek is not None and a.control.comm.seek.limit == 0.3
    assert [(k.agent, k.at) for k in a.kills] == [(3, 2.0)]
    assert a.channel.blackouts[0].agent == 1
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER / "grouping-4x4-mobile.toml", ["comm.loss.p=2"])
    assert info.value.file == "--set" and info.value.key == "comm.loss.p"


def test_link_overrides_become_channel_overrides():
    s = scenario_from_dict({**BASE, "comm": {"loss": {"model": "bernoulli", "p": 0.1}, "links": [
        {"sender": 1, "receiver": 2, "loss": {"model": "bernoulli", "p": 1.0}}, {"receiver": 3, "latency": 0.4}]}}, "d")
    ch = assemble(s).channel
    assert ch.link(1, 2).loss.p == 1.0 and ch.link(2, 1).loss.p == 0.1
    assert ch.link(0, 3).latency == 0.4 and ch.link(0, 3).loss.p == 0.1


def test_scenario_built_in_python_is_checked_too():
    s = scenario_from_dict(BASE, "d")
    with pytest.raises(ScenarioError) as info:
        msgspec.structs.replace(s, faults=FaultsConfig(kill=(KillConfig(agent=40, at=1.0),)))
    assert info.value.key == "faults.kill[0].agent"


def test_loss_sweep_file_plans_with_the_sweep_verb():
    from diffmas.sweeps.plan import load_sweep, plan_sweep

    path = COMM / "loss-sweep.toml"
    plan = plan_sweep(load_sweep(path), path)
    assert len(plan.runs) == 4 * 10 * 3 + 2 * 3  # the grid 4x4/9x9 x broadcast/range x p, and the GE rows
    assert [p.name for p in SWEEPS] == ["latency-sweep.toml", "loss-sweep.toml"]
    for p in SWEEPS:  # each sweep file plans, and each of its runs is a valid scenario
        assert plan_sweep(load_sweep(p), p).runs
