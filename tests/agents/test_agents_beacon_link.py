"""agents.beacon_link: a robot's radio over the keyed transport, on the in-memory bus."""

from __future__ import annotations

import math

import numpy as np

from diffmas.agents.beacon_link import BeaconLink, KeyedParams
from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick
from diffmas.bus.spatial import CellGrid
from diffmas.bus.transport import MemoryBus, MemoryHub

KEYS = Keys("t")


def state(agent: int, tick: int, x: float, y: float, transmit: bool = True) -> AgentTick:
    return AgentTick(tick=tick, t=0.2 * tick, agent=agent, position=(x, y), velocity=(0.0, 0.0), sensors=b"",
                     transmit=transmit)


def ids(*values: int) -> np.ndarray:
    return np.array(values, dtype=np.uint32)


def make(hub: MemoryHub, agent: int, start: tuple[float, float], reach: float | None = 0.2,
         cell: float = 0.1, margin: float = 0.1) -> BeaconLink:
    return BeaconLink(MemoryBus(hub), KEYS, agent, KeyedParams(cell=cell, reach=reach, margin=margin, wait=1.0),
                      start, on_arrival=lambda: None)


def test_only_the_neighbourhood_is_delivered():
    hub = MemoryHub()
    me = make(hub, 0, (0.5, 0.5))
    senders = {1: (0.55, 0.5), 2: (0.5, 0.75), 3: (0.95, 0.95), 4: (0.05, 0.5)}
    links = {a: make(hub, a, p) for a, p in senders.items()}
    for a, (x, y) in senders.items():
        links[a].send(state(a, 0, x, y))
    me.send(state(0, 0, 0.5, 0.5))  # its own beacon loops back and is ignored
    hub.run()
    # 0.5 + reach 0.2 + margin 0.1: robots 1 and 2 are in subscribed cells, 3 and 4 are not.
    assert set(me.buffer) == {(1, 0), (2, 0)}
    assert me.received == 2
    cells = CellGrid(0.1).cells_within(0.5, 0.5, 0.2 + 0.1)
    assert me.cells == cells
    assert all(CellGrid(0.1).cell_of(*p) in cells for a, p in senders.items() if a in (1, 2))


def test_take_names_order_and_missing():
    hub = MemoryHub()
    me, other = make(hub, 0, (0.5, 0.5)), make(hub, 1, (0.5, 0.6))
    other.send(state(1, 0, 0.5, 0.6))
    other.send(state(1, 1, 0.5, 0.61))
    other.send(state(1, 2, 0.5, 0.62, transmit=False))  # radio off: nothing sent
    hub.run()
    assert me.ready(ids(1, 1), ids(1, 0)) and not me.ready(ids(1), ids(2))
    got = me.take(ids(1, 1), ids(1, 0))
    assert list(zip(got.agent.tolist(), got.seq.tolist())) == [(1, 1), (1, 0)]
    assert got.position[0].tolist() == [0.5, 0.61] and got.t.tolist() == [0.2, 0.0] and me.missing == 0
    assert len(me.take(ids(1), ids(2))) == 0 and me.missing == 1
    other.send(state(1, 3, 0.5, 0.6))
    other.send(state(1, 4, 0.5, 0.6))
    hub.run()
    me.forget_before(4)
    assert set(me.buffer) == {(1, 4)}


def test_follow_renews_subscriptions_before_the_robot_can_leave_them():
    hub = MemoryHub()
    me = make(hub, 0, (0.2, 0.2), reach=0.15, cell=0.05, margin=0.05)
    first = me.cells
    me.follow((0.2, 0.2), (0.0, 0.0), (0.0, 0.0), 0.2)  # at rest: nothing to do
    assert me.cells == first
    # Moving at 0.5/s for 0.2 s: up to 0.1 away, beyond the 0.05 margin: renewed around
    # here with twice the step as slack.
    me.follow((0.22, 0.2), (0.5, 0.0), (0.0, 0.0), 0.2)
    assert me.cells == CellGrid(0.05).cells_within(0.22, 0.2, 0.15 + 2 * 0.1 * (1 + 1e-9))
    # The invariant: wherever it ends up within the step, its whole hearing disc is subscribed.
    for k in range(9):
        ang = 2 * math.pi * k / 9
        x, y = 0.22 + 0.1 * math.cos(ang), 0.2 + 0.1 * math.sin(ang)
        assert CellGrid(0.05).cells_within(x, y, 0.15) <= me.cells
    # Unsubscribed cells deliver nothing any more.
    far = make(hub, 5, (0.9, 0.9), reach=0.15, cell=0.05, margin=0.05)
    far.send(state(5, 0, 0.9, 0.9))
    hub.run()
    assert me.received == 0


def test_broadcast_hears_everyone_and_bad_payloads_are_counted():
    hub = MemoryHub()
    me = make(hub, 0, (0.5, 0.5), reach=None)
    make(hub, 1, (0.99, 0.01)).send(state(1, 0, 0.99, 0.01))
    bus = MemoryBus(hub)
    bus.publish(KEYS.beacon((3, 3), 9), b"\x00not json")
    bus.publish(KEYS.beacon((3, 3), 9), codec.encode(state(9, 0, 0.3, 0.3)))  # an AgentTick, not a Beacon
    hub.run()
    assert set(me.buffer) == {(1, 0)} and me.rejected == 2
