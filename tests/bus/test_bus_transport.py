"""bus.transport (MemoryBus/MemoryHub) and world.seeds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.bus.transport import MemoryBus, MemoryHub, matches
from diffmas.world.seeds import stream


def collector():
    got: list[tuple[str, bytes]] = []
    return got, lambda k, p: got.append((k, p))


@pytest.mark.parametrize(
    "expr,key,expected",
    [
        ("a/*/c", "a/b/c", True),
        ("a/*/c", "a/b/x/c", False),
        ("a/*/c", "a/c", False),
        ("a/*", "a/b", True),
        ("a/*", "a/b/c", False),
        ("a/**", "a/b", True),
        ("a/**", "a/b/c/d", True),
        ("a/**", "a", True),  # ** matches zero chunks
        ("a/**", "ab/c", False),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/x/y/c", True),
        ("a/**/c", "a/x/y/d", False),
        ("a/b", "a/b", True),
        ("a/b", "a/bb", False),
        ("**", "anything/at/all", True),
    ],
)
def test_matches(expr, key, expected):
    assert matches(expr, key) is expected


def test_wildcard_delivery():
    hub = MemoryHub()
    bus = MemoryBus(hub)
    one, h1 = collector()
    many, h2 = collector()
    exact, h3 = collector()
    bus.subscribe("d/r/agent/*/beacon", h1)
    bus.subscribe("d/r/**", h2)
    bus.subscribe("d/r/plant/sensors", h3)
    keys = ["d/r/agent/1/beacon", "d/r/agent/1/cmd", "d/r/plant/sensors", "d/r/agent/2/x/beacon", "d/q/agent/1/beacon"]
    for i, k in enumerate(keys):
        bus.publish(k, bytes([i]))
    assert bus.dispatch() == len(keys)
    assert one == [("d/r/agent/1/beacon", b"\x00")]
    assert [k for k, _ in many] == keys[:4]
    assert exact == [("d/r/plant/sensors", b"\x02")]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.sampled_from(["a/x", "a/y", "b/z"]), st.binary(max_size=4)), max_size=30))
def test_fifo_across_buses_and_keys(events):
    hub = MemoryHub()
    buses = [MemoryBus(hub) for _ in range(3)]
    got, h = collector()
    buses[0].subscribe("**", h)
    for who, key, payload in events:
        buses[who].publish(key, payload)
    assert hub.run() == len(events)
    assert got == [(k, p) for _, k, p in events]
    assert hub.delivered == len(events)


def test_messages_published_by_handlers_go_to_the_back_of_the_queue():
    hub = MemoryHub()
    bus = MemoryBus(hub)
    order: list[str] = []

    def on_a(key, payload):
        order.append(key)
        if payload == b"0":
            bus.publish("b", b"from-a")

    bus.subscribe("a", on_a)
    bus.subscribe("b", lambda k, p: order.append(k + ":" + p.decode()))
    bus.publish("a", b"0")
    bus.publish("a", b"1")
    assert bus.dispatch() == 3
    assert order == ["a", "a", "b:from-a"]


def test_handlers_called_in_subscription_order_and_late_subscriber_sees_only_later():
    hub = MemoryHub()
    bus = MemoryBus(hub)
    calls: list[str] = []
    bus.subscribe("k", lambda k, p: calls.append("first"))
    bus.subscribe("k", lambda k, p: calls.append("second"))
    bus.publish("k", b"")
    bus.dispatch()
    assert calls == ["first", "second"]
    late, h = collector()
    bus.subscribe("k", h)  # must invalidate the route cache
    bus.publish("k", b"x")
    bus.dispatch()
    assert late == [("k", b"x")]
    assert calls == ["first", "second", "first", "second"]


def test_publish_copies_the_payload():
    hub = MemoryHub()
    bus = MemoryBus(hub)
    got, h = collector()
    bus.subscribe("k", h)
    buf = bytearray(b"abc")
    bus.publish("k", buf)
    buf[0] = ord("z")
    bus.dispatch()
    assert got == [("k", b"abc")] and type(got[0][1]) is bytes


def test_run_is_bounded():
    hub = MemoryHub()
    bus = MemoryBus(hub)
    for i in range(5):
        bus.publish("k", bytes([i]))
    assert hub.run(max_messages=2) == 2
    assert len(hub.queue) == 3
    assert bus.dispatch() == 3
    assert bus.dispatch() == 0


def test_tokens_seen_by_late_and_early_watchers():
    hub = MemoryHub()
    a, b = MemoryBus(hub), MemoryBus(hub)
    early: list[tuple[str, bool]] = []
    a.watch_tokens("d/r/ready/**", lambda k, alive: early.append((k, alive)))
    b.declare_token("d/r/ready/agent/1/pid5")
    b.declare_token("d/r/ready/agent/0/pid5")
    b.declare_token("d/r/alive/agent/0")
    assert early == [("d/r/ready/agent/1/pid5", True), ("d/r/ready/agent/0/pid5", True)]
    late: list[tuple[str, bool]] = []
    a.watch_tokens("d/r/ready/**", lambda k, alive: late.append((k, alive)))
    # A late watcher is told of every existing matching token at once (sorted).
    assert late == [("d/r/ready/agent/0/pid5", True), ("d/r/ready/agent/1/pid5", True)]
    b.undeclare_token("d/r/ready/agent/1/pid5")
    assert early[-1] == ("d/r/ready/agent/1/pid5", False) and late[-1] == ("d/r/ready/agent/1/pid5", False)
    later: list[tuple[str, bool]] = []
    a.watch_tokens("d/r/ready/**", lambda k, alive: later.append((k, alive)))
    assert later == [("d/r/ready/agent/0/pid5", True)]
    other: list[tuple[str, bool]] = []
    a.watch_tokens("d/q/**", lambda k, alive: other.append((k, alive)))
    assert other == []


# --- seeds ----------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**64 - 1), st.lists(st.one_of(st.text(max_size=8), st.integers(0, 1000)), max_size=3))
def test_stream_is_reproducible(seed, names):
    a = stream(seed, *names).random(8)
    b = stream(seed, *names).random(8)
    assert np.array_equal(a, b)


def test_streams_differ_by_name_seed_and_order():
    draws = {
        "base": stream(1, "sensor-noise"),
        "other-name": stream(1, "channel"),
        "other-seed": stream(2, "sensor-noise"),
        "two-names": stream(1, "sensor-noise", 0),
        "ab": stream(1, "a", "b"),
        "ba": stream(1, "b", "a"),
        "no-names": stream(1),
        "agent-1": stream(1, "agent", 1),
        "agent-2": stream(1, "agent", 2),
    }
    vals = {k: tuple(g.random(4)) for k, g in draws.items()}
    assert len(set(vals.values())) == len(vals)


def test_streams_are_independent_of_creation_order():
    a1 = stream(7, "x").random(5)
    g_y = stream(7, "y")
    g_y.random(100)
    a2 = stream(7, "x").random(5)
    assert np.array_equal(a1, a2)


def test_unsubscribing_a_handler_leaves_the_others_on_the_same_key():
    hub = MemoryHub()
    bus = MemoryBus(hub)
    got: dict[str, list[bytes]] = {"a": [], "b": []}

    class Node:
        def __init__(self, name: str) -> None:
            self.name = name

        def on(self, key: str, payload: bytes) -> None:
            got[self.name].append(payload)

    a, b = Node("a"), Node("b")
    bus.subscribe("cell/1/*", a.on)
    bus.subscribe("cell/1/*", b.on)
    bus.unsubscribe("cell/1/*", a.on)  # a bound method given again
    bus.publish("cell/1/x", b"1")
    hub.run()
    assert got == {"a": [], "b": [b"1"]}
