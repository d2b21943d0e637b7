"""Fuzzing the scenario loader (hypothesis): TOML text, parsed dicts and ``--set`` overrides.

Whatever the input, the loader returns a :class:`Scenario` or raises
:class:`ScenarioError` — never anything else — and a scenario it accepts has only finite
numbers and loads again from its own dict to the same value.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffmas.scenario.root import Scenario, ScenarioError, load_scenario, scenario_from_dict, scenario_to_dict
from tests.helpers import PAPER
from tests.strategies import all_finite

FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
BASES = [PAPER / "grouping-2x2-mobile.toml", PAPER.parent / "comm" / "lossy-4x4.toml",
         PAPER.parent / "comm" / "kill-4x4.toml"]
BASE_DICTS = [scenario_to_dict(load_scenario(p)) for p in BASES]

junk_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=12)
    | st.sampled_from([float("nan"), float("inf"), -0.0, 1e308, 5e-324, 2**63, -1, 0]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4),
    max_leaves=12,
)


def _accepted(s: Scenario) -> None:
    d = scenario_to_dict(s)
    assert all_finite(d)
    assert scenario_from_dict(d, "again") == s


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, prefix + (i,))
    return out


@FUZZ
@given(st.sampled_from(range(len(BASE_DICTS))), st.data())
def test_mutated_dicts_load_or_raise_scenario_error(base, data):
    raw = copy.deepcopy(BASE_DICTS[base])
    for _ in range(data.draw(st.integers(1, 3))):
        paths = _paths(raw)
        if not paths:
            break
        *head, last = data.draw(st.sampled_from(paths))
        node = raw
        for part in head:
            node = node[part]
        op = data.draw(st.sampled_from(["set", "delete", "add"]))
        if op == "set":
            node[last] = data.draw(junk_values)
        elif op == "delete":
            del node[last]
        elif isinstance(node, dict):
            node[data.draw(st.text(max_size=10))] = data.draw(junk_values)
    try:
        s = scenario_from_dict(raw, "fuzz")
    except ScenarioError as exc:
        assert str(exc).startswith("fuzz")
        return
    _accepted(s)


@FUZZ
@given(st.dictionaries(st.text(max_size=10), junk_values, max_size=6))
def test_arbitrary_dicts_load_or_raise_scenario_error(raw):
    try:
        s = scenario_from_dict(raw, "fuzz")
    except ScenarioError:
        return
    _accepted(s)


toml_literals = st.sampled_from([
    "nan", "inf", "-inf", "+nan", "1e999", "-1e999", "99999999999999999999", "0x7fffffffffffffff", "-0.0", "1_000",
    '"text"', "'lit'", '"""multi\nline"""', "[1, 2]", "[]", "[[1], ['a']]", "{a = 1}", "{}", "true", "false",
    "1979-05-27T07:32:00Z", "07:32:00", "1979-05-27", '"\\ud800"', "[{position=[0.3,0.6], rate=1e999, decay=1.0}]",
    "", "=", "[plant", "]]", '"unterminated', "0.4", "3", "-3",
])


@FUZZ
@given(st.sampled_from(BASES), st.data())
def test_mutated_toml_text_loads_or_raises_scenario_error(tmp_path_factory, base, data):
    lines = Path(base).read_text().splitlines()
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(lines) - 1))
        op = data.draw(st.sampled_from(["value", "delete", "duplicate", "insert", "table"]))
        if op == "value" and "=" in lines[i]:
            lines[i] = lines[i].split("=", 1)[0] + "= " + data.draw(toml_literals)
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "table":
            lines.insert(i, data.draw(st.sampled_from(["[plant]", "[[plant.sources]]", "[x]", "[agents.grid]",
                                                       "[[faults.kill]]", "[comm.loss]"])))
        else:
            lines.insert(i, data.draw(st.text(max_size=30)))
        if not lines:
            break
    path = tmp_path_factory.mktemp("toml") / "s.toml"
    path.write_text("\n".join(lines), encoding="utf-8", errors="surrogatepass")
    try:
        s = load_scenario(path)
    except ScenarioError as exc:
        assert str(exc).startswith(str(path))
        return
    _accepted(s)


@FUZZ
@given(st.binary(max_size=200))
def test_arbitrary_bytes_as_a_scenario_file(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("bytes") / "s.toml"
    path.write_bytes(raw)
    try:
        _accepted(load_scenario(path))
    except ScenarioError:
        pass


set_keys = st.sampled_from(["agents.grid", "plant.dt", "plant.sources[0].rate", "plant.sources[9].rate", "duration",
                            "comm.loss.p", "faults.kill", "faults.kill[0].agent", "clock.mode", "name", "seed",
                            "plant", "agents", "x.y", "plant.sources[-1]", "plant.sources[a]", "", "."])


@FUZZ
@given(st.lists(st.one_of(st.tuples(set_keys, toml_literals).map("=".join), st.text(max_size=30)), max_size=3),
       st.one_of(st.none(), st.integers(-(2**70), 2**70)))
def test_overrides_and_seed_load_or_raise_scenario_error(overrides, seed):
    try:
        s = load_scenario(BASES[0], overrides, seed)
    except ScenarioError:
        return
    _accepted(s)
    assert math.isfinite(s.duration)
