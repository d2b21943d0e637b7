"""Tests of the strict scenario loader (diffmas/scenario/root.py)."""

import json
import os
import pickle
from pathlib import Path

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffmas.scenario.root import (
    AgentConfig,
    PlantConfig,
    Scenario,
    ScenarioError,
    Source,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
    schema_markdown,
    schema_rows,
)

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper"
TABLE_II = {1: 320.0, 2: 81.0, 3: 36.0, 4: 20.25, 9: 4.0}

MINIMAL = 'name = "t"\n[agents]\ngrid = 2\n'


@pytest.fixture
def write(tmp_path):
    """Write a scenario file and return its path (as str)."""

    def _write(text: str | bytes, name: str = "x.toml") -> str:
        p = tmp_path / name
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)
        return str(p)

    return _write


def error(path, overrides=(), seed=None) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides, seed=seed)
    return info.value


# ---------------------------------------------------------------- paper files


@pytest.mark.parametrize(
    "n,kind",
    [(1, "static")] + [(n, k) for n in (2, 3, 4, 9) for k in ("static", "mobile")],
)
def test_paper_scenarios_load(n, kind):
    s = load_scenario(PAPER / f"grouping-{n}x{n}-{kind}.toml")
    assert s.name == f"grouping-{n}x{n}-{kind}"
    assert s.seed == 1 and s.duration == 5.0
    assert s.agents.grid == n and s.n_agents == n * n
    assert s.agents.mobile is (kind == "mobile")
    assert s.agents.spray_gain == TABLE_II[n]
    assert s.steps == 2500 and s.start_step == 200 and s.period_steps == 100
    # Everything else is at the defaults.
    defaults = Scenario(name=s.name, seed=1, agents=AgentConfig(grid=n, mobile=s.agents.mobile,
                                                                spray_gain=TABLE_II[n]))
    assert s == defaults


def test_paper_directory_has_the_nine_files():
    assert len(list(PAPER.glob("grouping-*x*-*.toml"))) == 9


def test_grid_layout_and_ids():
    s = scenario_from_dict({"name": "g", "agents": {"grid": 2}}, "d")
    assert s.initial_positions == [(1 / 3, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 1 / 3), (2 / 3, 2 / 3)]
    one = scenario_from_dict({"name": "g", "agents": {"grid": 1}}, "d")
    assert one.initial_positions == [(0.5, 0.5)]


def test_positions_layout():
    s = scenario_from_dict({"name": "p", "agents": {"positions": [[0.1, 0.2], [0.9, 1.0]]}}, "d")
    assert s.n_agents == 2 and s.initial_positions == [(0.1, 0.2), (0.9, 1.0)]


def test_defaults_match_model():
    s = Scenario(name="d", agents=AgentConfig(grid=1))
    assert s.plant.sources == (Source(position=(0.75, 0.35), rate=20.0, decay=1.0),)
    assert (s.plant.diffusivity, s.plant.intervals, s.plant.dt) == (0.01, 30, 0.002)
    assert (s.agents.kp, s.agents.kv, s.agents.start_time, s.agents.control_period) == (3.0, 1.0, 0.4, 0.2)
    assert s.clock.mode == "lockstep" and s.sensors.clip_negative and s.recorder.enabled


# ---------------------------------------------------------------- bad files


def test_typo_key_suggests(write):
    e = error(write(MINIMAL + "[plant]\ndifusivity = 0.01\n"))
    assert e.key == "plant.difusivity"
    assert str(e).endswith("unknown key plant.difusivity; did you mean plant.diffusivity?")
    assert str(e).startswith(e.file + ": ")


def test_unknown_table_suggests(write):
    e = error(write(MINIMAL + "[plnt]\ndt = 0.002\n"))
    assert "unknown key plnt; did you mean plant?" in str(e)


def test_key_in_wrong_table_suggests_its_home(write):
    e = error(write('dt = 0.002\n' + MINIMAL))
    assert "unknown key dt; did you mean plant.dt?" in str(e)


def test_typo_inside_array_of_tables(write):
    e = error(write(MINIMAL + "[[plant.sources]]\nposition = [0.5, 0.5]\nrte = 1.0\ndecay = 0.0\n"))
    assert e.key == "plant.sources[0].rte"
    assert "did you mean plant.sources[0].rate?" in str(e)


def test_wrong_type(write):
    e = error(write(MINIMAL + '[plant]\nintervals = "30"\n'))
    assert e.key == "plant.intervals" and e.value == "30"
    assert 'plant.intervals = "30": expected an integer' in str(e)
    assert "got a string" in str(e)


def test_bool_is_not_a_number(write):
    e = error(write(MINIMAL + "[sensors]\nnoise_std = true\n"))
    assert "sensors.noise_std = true: expected a number >= 0 (rho), got a boolean" in str(e)


def test_negative_diffusivity(write):
    p = write(MINIMAL + "[plant]\ndiffusivity = -0.01\n")
    e = error(p)
    assert str(e) == f"{p}: plant.diffusivity = -0.01: must be > 0 (length^2/s)"
    assert (e.file, e.key, e.value) == (p, "plant.diffusivity", -0.01)


def test_nested_bound_has_dotted_key_and_unit(write):
    e = error(write(MINIMAL + "[[plant.sources]]\nposition = [0.5, 0.5]\nrate = -1.0\ndecay = 0.0\n"))
    assert e.key == "plant.sources[0].rate"
    assert "plant.sources[0].rate = -1.0: must be >= 0 (rho/s)" in str(e)


def test_source_outside_domain(write):
    e = error(write(MINIMAL + "[[plant.sources]]\nposition = [0.5, 1.5]\nrate = 1.0\ndecay = 0.0\n"))
    assert e.key == "plant.sources[0].position[1]" and "must be in [0, 1] (length)" in str(e)


def test_missing_source_field(write):
    e = error(write(MINIMAL + "[[plant.sources]]\nposition = [0.5, 0.5]\ndecay = 0.0\n"))
    assert e.key == "plant.sources[0].rate" and "required key is missing" in str(e)


def test_grid_zero(write):
    e = error(write('name = "t"\n[agents]\ngrid = 0\n'))
    assert e.key == "agents.grid" and "agents.grid = 0: must be in [1, 40]" in str(e)


def test_bad_enum(write):
    e = error(write(MINIMAL + '[clock]\nmode = "fast"\n'))
    assert 'clock.mode = "fast": must be one of "lockstep", "realtime"' in str(e)


def test_empty_name(write):
    e = error(write('name = ""\n[agents]\ngrid = 1\n'))
    assert e.key == "name"


def test_missing_name(write):
    e = error(write("[agents]\ngrid = 1\n"))
    assert e.key == "name" and "required key is missing" in str(e)


def test_infinite_value(write):
    e = error(write("duration = inf\n" + MINIMAL))
    assert e.key == "duration" and "must be finite" in str(e)


def test_missing_file(tmp_path):
    p = str(tmp_path / "nope.toml")
    e = error(p)
    assert e.file == p and e.key is None
    assert str(e).startswith(f"{p}: cannot read scenario file")


def test_directory_is_unreadable(tmp_path):
    e = error(tmp_path)
    assert e.file == str(tmp_path) and "cannot read scenario file" in str(e)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads anything")
def test_unreadable_file(write):
    p = write(MINIMAL)
    os.chmod(p, 0)
    e = error(p)
    assert e.file == p and "cannot read scenario file" in str(e)


def test_not_utf8(write):
    p = write(b'name = "\xff"\n')
    e = error(p)
    assert e.file == p and "UTF-8" in str(e)


def test_toml_syntax_error(write):
    p = write('name = "t"\n[agents\ngrid = 2\n')
    e = error(p)
    assert e.file == p and "TOML syntax error" in str(e) and "line 2" in str(e)


def test_duration_not_multiple_of_dt(write):
    e = error(write("duration = 5.001\n" + MINIMAL))
    assert e.key == "duration" and "whole multiple of plant.dt = 0.002 s" in str(e)


@pytest.mark.parametrize("key", ["start_time", "control_period"])
def test_agent_times_not_multiple_of_dt(write, key):
    e = error(write(MINIMAL + f"{key} = 0.201\n"))
    assert e.key == f"agents.{key}" and "whole multiple of plant.dt" in str(e)


def test_dt_change_must_keep_multiples(write):
    e = error(write(MINIMAL + "[plant]\ndt = 0.003\n"))
    assert e.key == "duration"


def test_duration_shorter_than_a_step(write):
    e = error(write("duration = 0.001\n" + MINIMAL))
    assert e.key == "duration"


def test_both_grid_and_positions(write):
    e = error(write(MINIMAL + "positions = [[0.5, 0.5]]\n"))
    assert e.key == "agents.grid" and "both set" in str(e)


def test_neither_grid_nor_positions(write):
    e = error(write('name = "t"\n'))
    assert e.key == "agents.grid" and "agents.positions" in str(e)


def test_empty_positions(write):
    e = error(write('name = "t"\n[agents]\npositions = []\n'))
    assert e.key == "agents.positions" and "at least 1 entry" in str(e)


def test_positions_must_be_pairs(write):
    e = error(write('name = "t"\n[agents]\npositions = [[0.1, 0.2, 0.3]]\n'))
    assert e.key == "agents.positions[0]" and "expected an array of 2 numbers" in str(e)


@pytest.mark.parametrize("integrator,limit", [("euler", "0.25"), ("rk4", "0.3482")])
def test_stability_limit(write, integrator, limit):
    # k dt / h^2 = 1 * 0.02 * 900 = 18: unstable for both.
    text = MINIMAL + f'[plant]\ndiffusivity = 1.0\ndt = 0.02\nintegrator = "{integrator}"\n'
    e = error(write(text))
    assert e.key == "plant.dt" and limit in str(e) and "need plant.dt <=" in str(e)


def test_rk4_allows_a_larger_step_than_euler(write):
    # k dt / h^2 = 0.1 * 0.03 * 100 = 0.3: above Euler's 0.25, below RK4's 0.348.
    head = 'name = "t"\nduration = 3.0\n[agents]\ngrid = 1\nstart_time = 0.3\ncontrol_period = 0.3\n'
    plant = "[plant]\ndiffusivity = 0.1\nintervals = 10\ndt = 0.03\n"
    s = load_scenario(write(head + plant + 'integrator = "rk4"\n'))
    assert (s.steps, s.start_step, s.period_steps) == (100, 10, 10)
    e = error(write(head + plant + 'integrator = "euler"\n', "e.toml"))
    assert e.key == "plant.dt" and "0.25" in str(e)


# ---------------------------------------------------------------- overrides


def test_set_nested_key(write):
    s = load_scenario(write(MINIMAL), ["plant.diffusivity=0.02", "agents.kp=2"])
    assert s.plant.diffusivity == 0.02 and s.agents.kp == 2.0


def test_set_grid_clears_positions_and_back(write):
    p = write('name = "t"\n[agents]\npositions = [[0.5, 0.5]]\n')
    s = load_scenario(p, ["agents.grid=3"])
    assert s.agents.grid == 3 and s.agents.positions is None and s.n_agents == 9
    s = load_scenario(write(MINIMAL, "y.toml"), ["agents.positions=[[0.2, 0.3]]"])
    assert s.agents.grid is None and s.initial_positions == [(0.2, 0.3)]


def test_set_list_of_tables(write):
    s = load_scenario(write(MINIMAL), ["plant.sources=[{position=[0.3,0.6], rate=20.0, decay=1.0}]"])
    assert s.plant.sources == (Source(position=(0.3, 0.6), rate=20.0, decay=1.0),)


def test_set_indexed_entry_of_default_list(write):
    s = load_scenario(write(MINIMAL), ["plant.sources[0].rate=5"])
    assert s.plant.sources == (Source(position=(0.75, 0.35), rate=5.0, decay=1.0),)
    e = error(write(MINIMAL), ["plant.sources[1].rate=5"])
    assert e.file == "--set" and "has 1 entry" in str(e)


def test_set_bare_string_and_quoted(write):
    s = load_scenario(write(MINIMAL), ["clock.mode=realtime", 'name="my run"'])
    assert s.clock.mode == "realtime" and s.name == "my run"


def test_set_unknown_key_suggests(write):
    e = error(write(MINIMAL), ["plant.difusivity=0.1"])
    assert e.file == "--set" and e.key == "plant.difusivity"
    assert str(e) == "--set: unknown key plant.difusivity; did you mean plant.diffusivity?"


def test_set_bad_value_is_blamed_on_set(write):
    e = error(write(MINIMAL), ["plant.diffusivity=-1"])
    assert str(e) == "--set: plant.diffusivity = -1: must be > 0 (length^2/s)"
    e = error(write(MINIMAL), ["plant.sources=[{position=[0.3,0.6], rate=-2.0, decay=1.0}]"])
    assert e.file == "--set" and e.key == "plant.sources[0].rate"


@pytest.mark.parametrize(
    "spec",
    ["agents.grid", "=3", "agents..grid=3", "plant.dt=0.0.2", "plant.sources=[{position=", "name=two words",
     "agents.grid=3\nseed=4", "name.x=1", "name[0]=1"],
)
def test_malformed_set(write, spec):
    e = error(write(MINIMAL), [spec])
    assert e.file == "--set" and str(e).startswith("--set: ")


def test_seed_argument(write):
    assert load_scenario(write(MINIMAL), seed=7).seed == 7
    e = error(write(MINIMAL), seed=-1)
    assert e.file == "--seed" and e.key == "seed"


# ---------------------------------------------------------------- dicts and round trip


def test_round_trip():
    for p in PAPER.glob("grouping-*x*-*.toml"):
        s = load_scenario(p)
        d = scenario_to_dict(s)
        assert json.loads(json.dumps(d)) == d
        assert scenario_from_dict(d, "round-trip") == s
    s = scenario_from_dict({"name": "p", "agents": {"positions": [[0.1, 0.2]]}}, "d")
    d = scenario_to_dict(s)
    assert "grid" not in d["agents"] and d["agents"]["positions"] == [[0.1, 0.2]]
    assert scenario_from_dict(d, "d") == s


def test_from_dict_names_source():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({"name": "x", "agents": {"grid": 41}}, "sweep.toml row 3")
    assert str(info.value).startswith("sweep.toml row 3: agents.grid = 41: must be in [1, 40]")


def test_direct_construction_is_validated():
    with pytest.raises(ScenarioError) as info:
        Scenario(name="x", agents=AgentConfig(grid=2), plant=PlantConfig(diffusivity=-1.0))
    assert info.value.file is None and info.value.key == "plant.diffusivity"
    s = Scenario(name="x", agents=AgentConfig(grid=2))
    with pytest.raises(ScenarioError):
        msgspec.structs.replace(s, duration=0.0011)


def test_error_pickles():
    e = ScenarioError("f.toml", "plant.dt", 0.5, "plant.dt = 0.5: bad")
    e2 = pickle.loads(pickle.dumps(e))
    assert (str(e2), e2.file, e2.key, e2.value) == (str(e), "f.toml", "plant.dt", 0.5)


def test_readme_key_table_is_current():
    readme = (ROOT / "scenarios" / "README.md").read_text()
    begin = readme.index("-->", readme.index("<!-- keys:begin")) + 4
    end = readme.index("<!-- keys:end -->")
    assert readme[begin:end] == schema_markdown()
    keys = {r["key"] for r in schema_rows()}
    assert {"plant.sources[].rate", "agents.grid", "clock.barrier_timeout"} <= keys


# ---------------------------------------------------------------- property test

_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _section(fields: dict[str, st.SearchStrategy]) -> st.SearchStrategy:
    """Dicts with a random subset of a table's keys (plus sometimes junk)."""
    return st.fixed_dictionaries({}, optional={**fields, "junk": _json}) | _json


_num = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 5) | st.sampled_from([0.002, 0.2, 0.4, 5.0])
_pair = st.lists(st.floats(-0.5, 1.5) | _json, min_size=0, max_size=3)
_source = _section({"position": _pair, "rate": _num, "decay": _num})
_near_valid = st.fixed_dictionaries(
    {},
    optional={
        "name": st.text(max_size=4) | _json,
        "seed": st.integers(-3, 2**70) | _json,
        "duration": _num,
        "clock": _section({"mode": st.sampled_from(["lockstep", "realtime", "x"]), "rate": _num,
                           "barrier_timeout": _num}),
        "plant": _section({"diffusivity": _num, "boundary": st.sampled_from(["neumann", "dirichlet", 1]),
                           "intervals": st.integers(-2, 3000) | _json, "dt": _num,
                           "integrator": st.sampled_from(["euler", "rk4", "x"]),
                           "sources": st.lists(_source, max_size=3) | _json}),
        "sensors": _section({"clip_negative": st.booleans() | _json, "noise_std": _num}),
        "agents": _section({"grid": st.integers(-1, 50) | st.none() | _json,
                            "positions": st.lists(_pair, max_size=3) | st.none() | _json,
                            "mobile": st.booleans(), "kp": _num, "kv": _num, "spray_gain": _num,
                            "start_time": _num, "control_period": _num,
                            "cell": st.sampled_from(["discrete", "polygon", "x"])}),
        "comm": _section({"mode": st.sampled_from(["broadcast", "range"])}),
        "recorder": _section({"enabled": st.booleans() | _json}),
    },
)


_good_values = st.sampled_from([0, 1, 2, 3, 0.0, 0.002, 0.01, 0.2, 0.4, 0.5, 1.0, 5.0, 20.0, True, False,
                                 "rk4", "euler", "realtime", "dirichlet", "polygon", [0.5, 0.5],
                                 [[0.2, 0.3]], [{"position": [0.5, 0.5], "rate": 1.0, "decay": 0.0}]])
_leaf_keys = [r["key"] for r in schema_rows() if "[]" not in r["key"]]


@st.composite
def _mutated(draw) -> dict:
    """A valid scenario dict with a few keys set to plausible or random values."""
    raw = scenario_to_dict(Scenario(name="base", agents=AgentConfig(grid=2)))
    for _ in range(draw(st.integers(0, 3))):
        key = draw(st.sampled_from(_leaf_keys + ["plant.typo", "nosuch"]))
        node = raw
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        if draw(st.booleans()) and leaf in node:
            del node[leaf]
        else:
            node[leaf] = draw(_good_values | _json)
    return raw


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=_mutated() | _near_valid | _json)
def test_arbitrary_dicts_raise_only_scenario_error(raw):
    try:
        s = scenario_from_dict(raw, "fuzz")
    except ScenarioError as e:
        assert str(e).startswith("fuzz: ")
        return
    assert scenario_from_dict(scenario_to_dict(s), "again") == s
    assert s.steps >= 1 and s.n_agents >= 1


def test_a_null_inside_controller_params_survives_the_round_trip():
    """The table is the user's: a null in it is a value (found by the fuzz test above)."""
    raw = scenario_to_dict(load_scenario(PAPER / "grouping-2x2-mobile.toml"))
    raw["agents"]["controller_params"] = {"": None, "gains": [1.0, None], "nested": {"k": None}}
    s = scenario_from_dict(raw, "fuzz")
    assert s.agents.controller_params == {"": None, "gains": [1.0, None], "nested": {"k": None}}
    assert scenario_from_dict(scenario_to_dict(s), "again") == s


_set_keys = st.sampled_from(["agents.grid", "agents.positions", "agents.positions[0]", "plant", "plant.sources[0].rate",
                             "plant.sources[2]", "plant.sources[0].position[1]", "name", "name.x", "seed", "x.y"])
_set_values = st.text(max_size=12) | st.sampled_from(["3", "-1", "[0.1, 0.2]", "[[0.1, 0.2]]", "{a = 1}", "realtime",
                                                     "[{position=[0.1,0.1], rate=1.0, decay=0.0}]"])


@settings(max_examples=200, deadline=None)
@given(ov=st.lists(st.tuples(_set_keys | st.text(max_size=6), _set_values), max_size=3))
def test_arbitrary_overrides_raise_only_scenario_error(ov):
    try:
        load_scenario(PAPER / "grouping-2x2-mobile.toml", [f"{k}={v}" for k, v in ov])
    except ScenarioError:
        pass


def test_scenario_from_dict_applies_overrides_without_changing_its_input():
    raw = scenario_to_dict(load_scenario(PAPER / "grouping-2x2-mobile.toml"))
    before = json.dumps(raw, sort_keys=True)
    s = scenario_from_dict(raw, "rec.mcap (diffmas.run metadata)", ["agents.kp=4", "agents.positions=[[0.5, 0.5]]"])
    assert s.agents.kp == 4.0 and s.agents.grid is None and s.n_agents == 1
    assert json.dumps(raw, sort_keys=True) == before
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(raw, "rec.mcap (diffmas.run metadata)", ["plant.dt=-1"])
    assert info.value.file == "--set" and str(info.value) == "--set: plant.dt = -1: must be > 0 (s)"
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({**raw, "duration": -1.0}, "rec.mcap (diffmas.run metadata)", ["agents.kp=4"])
    assert str(info.value).startswith("rec.mcap (diffmas.run metadata): duration = -1.0: must be > 0")
