"""The plant node's barrier over the in-memory bus: timeouts count from when a tick began."""

from __future__ import annotations

import numpy as np

from bus import codec
from bus.keys import Keys
from bus.messages import Start
from bus.transport import MemoryBus, MemoryHub
from plant.node import PlantNode, Schedule
from plant.world import PlantParams


def _plant(realtime: bool = False) -> tuple[PlantNode, MemoryHub, Keys]:
    keys = Keys("t")
    hub = MemoryHub()
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), np.array([[0.5, 0.5]]), Schedule(30, 10, 10),
                     barrier_timeout=5.0, realtime=realtime)
    bus = MemoryBus(hub)
    bus.declare_token(keys.ready("agent", 0, 1))
    bus.publish(keys.start, codec.encode(Start(expect=("agent/0",), wall_time=0.0)))
    hub.run()
    return node, hub, keys


def test_barrier_timeout_counts_from_the_first_poll_after_the_tick():
    node, _, _ = _plant()
    assert node.started and node.tick == 0
    # The tick began inside a handler, which has no clock; a late first poll must not
    # count the time before it as lateness.
    node.poll(1000.0)
    node.poll(1004.9)
    assert node.live == [0]
    node.poll(1005.1)
    assert node.live == [] and node.stats.dropped_agents == {"0": 0}


def test_realtime_clock_starts_at_the_first_poll():
    node, _, _ = _plant(realtime=True)
    node.poll(500.0)
    assert node.core.step == 0
    node.poll(500.0 + 15.5 * 0.002)
    assert node.core.step == 15 and node.tick == 0
