"""bus.keys and bus.catalog: one run's key expressions (built from bus.topics), isolation, parsing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.bus.catalog import type_for_key
from diffmas.bus.keys import ROOT, Keys, check_run_id
from diffmas.bus.messages import AgentTick, Beacon, Command, Done, Shutdown, Start, Status, Tick
from diffmas.bus.transport import matches

run_ids = st.text(alphabet="abcXYZ019_.-", min_size=1, max_size=12)


def all_concrete_keys(k: Keys) -> list[str]:
    return [
        k.start, k.shutdown, k.status, k.done, k.tick, k.agent_tick(0), k.agent_tick(17), k.agent_tick(3),
        k.cmd(3), k.cmd(0), k.alive("plant"), k.alive("agent", 4), k.ready("agent", 4, pid=123), k.diag("rejected"),
        k.beacon((0, 1), 3), k.beacon((1, 0), 3),
    ]


def all_patterns(k: Keys) -> list[str]:
    return [k.everything, k.all_cmds, k.all_alive, k.all_ready, k.all_beacons, k.beacon_cell((0, 1))]


def test_layout():
    k = Keys("run1")
    assert k.prefix == f"{ROOT}/run1" == "diffmas/run1"
    assert k.tick == "diffmas/run1/clock/tick"
    assert k.start == "diffmas/run1/clock/start"
    assert k.done == "diffmas/run1/clock/done"
    assert k.shutdown == "diffmas/run1/clock/shutdown"
    assert k.status == "diffmas/run1/plant/status"
    assert k.cmd(5) == "diffmas/run1/agent/5/cmd"
    assert k.agent_tick(5) == "diffmas/run1/agent/5/tick"
    assert k.state_v1(5) == "diffmas/run1/agent/5/state"  # protocol version 1, read from old recordings
    assert k.ready("agent", 2, pid=99) == "diffmas/run1/ready/agent/2/pid99"
    assert k.alive("plant") == "diffmas/run1/alive/plant/0"


def test_removed_keys_are_gone():
    # Sensor samples travel inside the tick: no sensors key.
    assert not hasattr(Keys("run1"), "sensors")


def test_keyed_beacons_match_their_cell_only():
    k = Keys("run1")
    assert k.beacon((2, 5), 7) == "diffmas/run1/beacon/2/5/7"
    assert matches(k.beacon_cell((2, 5)), k.beacon((2, 5), 7))
    for other in ((5, 2), (2, 4), (3, 5)):
        assert not matches(k.beacon_cell(other), k.beacon((2, 5), 7))
    assert matches(k.all_beacons, k.beacon((0, 0), 0)) and matches(k.everything, k.beacon((0, 0), 0))
    assert not matches(Keys("run2").all_beacons, k.beacon((0, 0), 0))
    assert type_for_key(k, k.beacon((2, 5), 7)) is Beacon
    assert type_for_key(k, "diffmas/run1/beacon/2/x/7") is None


def test_concrete_keys_are_distinct_and_wildcard_free():
    k = Keys("r")
    keys = all_concrete_keys(k)
    assert len(keys) == len(set(keys))
    for key in keys:
        assert key.startswith(k.prefix + "/")
        assert "*" not in key and "$" not in key and "//" not in key and not key.endswith("/")


def test_everything_covers_every_key_of_the_run():
    k = Keys("r")
    for key in all_concrete_keys(k):
        assert matches(k.everything, key)


def test_wildcard_patterns_of_a_run():
    k = Keys("r")
    assert matches(k.all_cmds, k.cmd(0)) and matches(k.all_cmds, k.cmd(999))
    assert matches(k.all_cmds, k.cmd(2)) and not matches(k.all_cmds, k.agent_tick(2))
    assert not matches(k.all_cmds, k.tick) and not matches(k.all_cmds, k.status)
    assert matches(k.all_alive, k.alive("agent", 3)) and not matches(k.all_alive, k.ready("agent", 3))
    assert matches(k.all_ready, k.ready("agent", 3, 7)) and not matches(k.all_ready, k.alive("agent", 3))


@settings(max_examples=40, deadline=None)
@given(run_ids, run_ids)
def test_prefix_isolation(a, b):
    if a == b:
        return
    ka, kb = Keys(a), Keys(b)
    for pattern in all_patterns(ka):
        for key in all_concrete_keys(kb):
            assert not matches(pattern, key), (pattern, key)
    for key in all_concrete_keys(kb):
        assert type_for_key(ka, key) is None
        assert ka.agent_of(key) is None
        assert ka.parse_token(key) is None


def test_prefix_isolation_similar_names():
    # One run id a prefix of another must not capture the other's keys.
    ka, kb = Keys("a"), Keys("ab")
    for key in all_concrete_keys(kb):
        assert not matches(ka.everything, key)
        assert ka.agent_of(key) is None and ka.parse_token(key) is None and type_for_key(ka, key) is None


@pytest.mark.parametrize("good", ["a", "run-1", "A.b_c", "0", "x" * 64, "...", "-"])
def test_valid_run_ids(good):
    assert check_run_id(good) == good
    Keys(good)


@pytest.mark.parametrize(
    "bad",
    ["", "a/b", "*", "**", "a*", "a b", "$x", "a?b", "a#b", "x" * 65, "é", "/", "a\tb", "\nabc"],
)
def test_invalid_run_ids_rejected(bad):
    with pytest.raises(ValueError):
        check_run_id(bad)
    with pytest.raises(ValueError):
        Keys(bad)


def test_run_id_with_trailing_newline_rejected():
    with pytest.raises(ValueError):
        check_run_id("abc\n")


def test_parse_token_round_trips():
    k = Keys("r")
    assert k.parse_token(k.alive("plant")) == ("alive", "plant", "0", 0)
    assert k.parse_token(k.alive("agent", 12)) == ("alive", "agent", "12", 0)
    assert k.parse_token(k.ready("agent", 12, pid=4321)) == ("ready", "agent", "12", 4321)
    assert k.parse_token(k.ready("recorder", "main")) == ("ready", "recorder", "main", 0)


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["plant", "agent", "recorder"]), st.integers(0, 10**6), st.integers(0, 2**31))
def test_parse_token_property(role, ident, pid):
    k = Keys("r")
    assert k.parse_token(k.alive(role, ident)) == ("alive", role, str(ident), 0)
    assert k.parse_token(k.ready(role, ident, pid)) == ("ready", role, str(ident), pid)


@pytest.mark.parametrize(
    "key",
    [
        "diffmas/r/alive/plant",  # too short
        "diffmas/r/alive/plant/0/extra",
        "diffmas/r/ready/agent/1",  # no pid chunk
        "diffmas/r/ready/agent/1/pid",
        "diffmas/r/ready/agent/1/pidx",
        "diffmas/r/ready/agent/1/123",
        "diffmas/r/ready/agent/1/pid1/x",
        "diffmas/r/agent/1/cmd",
        "diffmas/r/agent/1/state",
        "diffmas/r/clock/tick",
        "diffmas/other/alive/plant/0",
        "other/r/alive/plant/0",
        "diffmas/r",
        "",
    ],
)
def test_parse_token_rejects(key):
    assert Keys("r").parse_token(key) is None


def test_agent_of():
    k = Keys("r")
    for i in (0, 1, 42, 10**6):
        assert k.agent_of(k.cmd(i)) == i
        assert k.agent_of(k.agent_tick(i)) == i
    assert k.agent_of("diffmas/r/agent/7") == 7
    for key in ("diffmas/r/agent/x/state", "diffmas/r/agent//cmd", "diffmas/r/agent/-1/cmd",
                k.tick, k.status, k.start, "diffmas/q/agent/1/cmd", "diffmas/r/agent/1.5/cmd", k.all_cmds):
        assert k.agent_of(key) is None


@settings(max_examples=40, deadline=None)
@given(run_ids, st.integers(0, 10**6))
def test_agent_of_property(run, agent):
    k = Keys(run)
    assert k.agent_of(k.cmd(agent)) == agent
    assert k.agent_of(k.agent_tick(agent)) == agent
    assert type_for_key(k, k.cmd(agent)) is Command
    assert type_for_key(k, k.agent_tick(agent)) is AgentTick


def test_agent_of_non_ascii_digit_is_none_not_an_exception():
    assert Keys("r").agent_of("diffmas/r/agent/\u00b2/cmd") is None


def test_parse_token_non_ascii_pid_is_none_not_an_exception():
    assert Keys("r").parse_token("diffmas/r/ready/agent/0/pid\u00b2") is None


def test_catalog_types():
    k = Keys("r")
    assert type_for_key(k, k.start) is Start
    assert type_for_key(k, k.done) is Done
    assert type_for_key(k, k.shutdown) is Shutdown
    assert type_for_key(k, k.tick) is Tick
    assert type_for_key(k, "diffmas/r/clock/tick") is Tick
    assert type_for_key(k, k.status) is Status
    assert type_for_key(k, k.agent_tick(3)) is AgentTick
    assert type_for_key(k, k.state_v1(3)) is None  # protocol version 1: only recorder.legacy reads it
    assert type_for_key(k, k.cmd(3)) is Command
    for key in (k.alive("plant"), k.ready("agent", 1, 2), k.diag("x"), "diffmas/r/agent/x/cmd",
                "diffmas/r/agent/1/other", "diffmas/r/agent/1/cmd/x", "diffmas/q/clock/tick", k.prefix,
                # the keys of the old protocol carry nothing now
                "diffmas/r/plant/sensors", "diffmas/r/agent/3/beacon", "diffmas/r/clock/tick/x"):
        assert type_for_key(k, key) is None


def test_beacon_key_only_under_beacon():
    # A Beacon has a key of its own only in the keyed transport (beacon/<cx>/<cy>/<id>).
    k = Keys("r")
    for key in all_concrete_keys(k):
        assert (type_for_key(k, key) is Beacon) == key.startswith(k.prefix + "/beacon/")


@pytest.mark.parametrize(("key", "kind"), [
    ("diffmas/r/agent/3/cmd", "agent/*/cmd"),
    ("diffmas/r/agent/007/tick", "agent/*/tick"),
    ("diffmas/r/agent/3/notice", "agent/*/notice"),
    ("diffmas/r/agent/3/state", "agent/3/state"),  # protocol version 1: no message of this version
    ("diffmas/r/agent/x/cmd", "agent/x/cmd"),
    ("diffmas/r/beacon/2/5/7", "beacon/**"),
    ("diffmas/r/beacon", "beacon/**"),
    ("diffmas/r/ready/agent/3/pid7", "ready/agent/*"),
    ("diffmas/r/ready/agent/3", "ready/agent/*"),
    ("diffmas/r/ready/agent", "ready/agent"),
    ("diffmas/r/alive/plant/0", "alive/plant/*"),
    ("diffmas/r/clock/tick", "clock/tick"),
    ("diffmas/r/diag/run", "diag/run"),
    ("diffmas/r/" + "x" * 70, "x" * 64 + "..."),
    ("diffmas/q/clock/tick", "other"),
    ("diffmas/r", "other"),
])
def test_kind_folds_ids(key, kind):
    """What a refused payload's key counts under (Rejected.by_kind)."""
    assert Keys("r").kind(key) == kind


def test_run_info_key():
    k = Keys("r")
    assert k.run_info == k.diag("run") == "diffmas/r/diag/run"
    assert k.all_agent_ticks == "diffmas/r/agent/*/tick" and k.agents_ready == "diffmas/r/ready/agent/**"
    assert k.beacon_cell((2, 5)) == "diffmas/r/beacon/2/5/*" and k.all_beacons == "diffmas/r/beacon/**"
    assert (k.all_alive, k.all_ready, k.everything) == ("diffmas/r/alive/**", "diffmas/r/ready/**", "diffmas/r/**")
    assert k.relative(k.cmd(3)) == "agent/3/cmd" and k.relative("diffmas/rr/agent/3/cmd") is None
