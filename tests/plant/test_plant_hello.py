"""The plant's Hello check over the in-memory bus: only its own protocol version is welcomed.

A plant that took ``protocol > PROTOCOL_VERSION`` for "wrong" (instead of ``!=``) passed
every other test: here an older and a newer version are both refused, the equal one
accepted.
"""

from __future__ import annotations

import numpy as np
import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import PROTOCOL_VERSION, Hello, Start, Welcome
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.plant.node import PlantNode, Schedule
from diffmas.plant.world import PlantParams

OLDER = sorted({0, PROTOCOL_VERSION - 1})
NEWER = [PROTOCOL_VERSION + 1, PROTOCOL_VERSION + 97]


def _plant(n_agents: int = 2) -> tuple[PlantNode, MemoryBus, Keys, list[Welcome]]:
    """A plant with ``n_agents`` robots on a memory bus, and the Welcomes it sends, in order."""
    keys, hub = Keys("hello"), MemoryHub()
    positions = np.array([[0.25 + 0.5 * i / n_agents, 0.5] for i in range(n_agents)])
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), positions, Schedule(30, 10, 10), barrier_timeout=5.0)
    bus, welcomes = MemoryBus(hub), []
    bus.subscribe(keys.all_welcomes, lambda k, p: welcomes.append(codec.decode(Welcome, p)))
    return node, bus, keys, welcomes


def _hello(bus: MemoryBus, keys: Keys, agent: int, protocol: int) -> None:
    bus.publish(keys.hello(agent), codec.encode(Hello(agent=agent, protocol=protocol, name="test")))


def test_the_plants_own_version_is_welcomed():
    node, bus, keys, welcomes = _plant()
    _hello(bus, keys, 1, PROTOCOL_VERSION)
    bus.dispatch()
    assert [(w.agent, w.protocol, w.accepted, w.reason) for w in welcomes] == [(1, PROTOCOL_VERSION, True, "")]
    assert node.rejects.total == 0


@pytest.mark.parametrize("protocol", OLDER + NEWER)
def test_an_older_or_newer_version_is_refused_naming_both(protocol):
    node, bus, keys, welcomes = _plant()
    _hello(bus, keys, 0, protocol)
    bus.dispatch()
    assert len(welcomes) == 1, welcomes
    (w,) = welcomes
    assert (w.agent, w.protocol, w.accepted) == (0, PROTOCOL_VERSION, False)
    assert str(protocol) in w.reason and str(PROTOCOL_VERSION) in w.reason, w.reason
    assert node.rejects.total >= 1


@pytest.mark.parametrize("protocol", OLDER + NEWER)
def test_a_refused_agent_is_never_counted_ready(protocol):
    # Agent 1 speaks the plant's version, agent 0 another; both then declare ready.  The run
    # waits for both, so it must not begin: the refused robot is never counted ready.
    node, bus, keys, welcomes = _plant()
    for agent, version in ((0, protocol), (1, PROTOCOL_VERSION)):
        _hello(bus, keys, agent, version)
    bus.publish(keys.start, codec.encode(Start(expect=("agent/0", "agent/1"), wall_time=0.0)))
    bus.dispatch()
    assert sorted((w.agent, w.accepted) for w in welcomes) == [(0, False), (1, True)]
    for agent in (0, 1):
        bus.declare_token(keys.ready("agent", agent, 1))
    bus.dispatch()
    assert not node.started


def test_a_ready_token_without_a_hello_is_refused_and_never_counted():
    # A process that only declares robot 0's ready token: counted, refused on its welcome
    # key with the reason, kept out of the run; the plant's own readiness waits.
    node, bus, keys, welcomes = _plant()
    _hello(bus, keys, 1, PROTOCOL_VERSION)
    bus.dispatch()
    bus.publish(keys.start, codec.encode(Start(expect=("agent/0", "agent/1"), wall_time=0.0)))
    for agent in (0, 1):
        bus.declare_token(keys.ready("agent", agent, 1))
    bus.dispatch()
    assert not node.started and not node.welcomed
    assert [(w.agent, w.accepted, w.reason) for w in welcomes][-1] == (0, False, "declared ready without a Hello")
    assert node.refusals == {0: "declared ready without a Hello"} and node.rejects.total == 1
    # Its Hello, late but valid, admits it while the token is up: the run begins.
    _hello(bus, keys, 0, PROTOCOL_VERSION)
    bus.dispatch()
    assert node.welcomed and node.started and node.refusals == {}


def test_a_robot_refused_after_its_welcome_is_ready_no_more():
    node, bus, keys, welcomes = _plant()
    _hello(bus, keys, 0, PROTOCOL_VERSION)
    bus.dispatch()
    bus.declare_token(keys.ready("agent", 0, 1))
    assert "agent/0" in node.seen
    _hello(bus, keys, 0, PROTOCOL_VERSION + 1)
    bus.dispatch()
    assert "agent/0" not in node.seen and not node.welcomed and welcomes[-1].accepted is False


def test_a_hello_once_the_run_has_begun_changes_nobodys_place():
    node, bus, keys, welcomes = _plant()
    for agent in (0, 1):
        _hello(bus, keys, agent, PROTOCOL_VERSION)
    bus.dispatch()
    bus.publish(keys.start, codec.encode(Start(expect=("agent/0", "agent/1"), wall_time=0.0)))
    for agent in (0, 1):
        bus.declare_token(keys.ready("agent", agent, 1))
    bus.dispatch()
    assert node.started
    before = node.rejects.total
    _hello(bus, keys, 0, PROTOCOL_VERSION + 1)  # another process on robot 0's key
    _hello(bus, keys, 1, PROTOCOL_VERSION)  # a late retry
    bus.dispatch()
    assert [(w.agent, w.accepted) for w in welcomes[-2:]] == [(0, False), (1, True)]
    assert node.live == [0, 1] and node.admitted == {0, 1} and node.rejects.total == before + 1


def test_bogus_ready_tokens_are_counted_under_one_kind():
    # A stream of ready tokens of robots that never said Hello (or of no robot at all)
    # grows no table: each is counted under its folded key.
    node, bus, keys, _ = _plant()
    for agent in range(40):
        bus.declare_token(keys.ready("agent", agent, 1000 + agent))
    bus.dispatch()
    assert node.rejects.by_kind == {"ready/agent/*": 40}
