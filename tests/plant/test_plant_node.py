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
    assert node.live == [] and node.ledger.dropped.tick == {"0": 0}


def test_realtime_clock_starts_at_the_first_poll():
    node, _, _ = _plant(realtime=True)
    node.poll(500.0)
    assert node.core.step == 0
    node.poll(500.0 + 15.5 * 0.002)
    assert node.core.step == 15 and node.tick == 0


def _order_log(n_steps: int, agents: np.ndarray, expect: tuple[str, ...]) -> tuple[PlantNode, list[tuple]]:
    """Run a plant whose agents never answer (dropped at the barrier timeout) and log, in
    order, what it publishes: ("status", last t), ("diag", tick), ("done",)."""
    import json

    from bus.messages import Status

    keys, hub = Keys("order"), MemoryHub()
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), agents, Schedule(n_steps, 10, 10), barrier_timeout=5.0)
    obs, log = MemoryBus(hub), []
    obs.subscribe(keys.status, lambda k, p: log.append(("status", codec.decode(Status, p).t[-1])))
    obs.subscribe(keys.diag_comm, lambda k, p: log.append(("diag", json.loads(p)["tick"])))
    obs.subscribe(keys.done, lambda k, p: log.append(("done",)))
    for i in range(len(agents)):
        obs.declare_token(keys.ready("agent", i, 1))
    obs.publish(keys.start, codec.encode(Start(expect=expect, wall_time=0.0)))
    hub.run()
    node.poll(1000.0)
    node.poll(1005.1)  # past the barrier timeout: the agent is dropped at tick 0
    hub.run()
    return node, log


def test_with_no_live_agent_the_ticks_run_to_the_end_in_order():
    # Nobody answers once the only robot is dropped: the plant runs the rest of the ticks
    # itself, each tick's status and diag/comm before the next's, Done last.
    node, log = _order_log(30, np.array([[0.5, 0.5]]), ("agent/0",))
    assert node.finished and log[-1] == ("done",)
    times = [e[1] for e in log if e[0] == "status"]
    diags = [e[1] for e in log if e[0] == "diag"]
    assert times == sorted(times) and len(times) == len(node.ticks) + 1 and diags == [0, 1]


def test_a_long_run_without_agents_is_a_loop_not_a_recursion():
    node, log = _order_log(30_000, np.array([[0.5, 0.5]]), ("agent/0",))  # 3 000 ticks
    assert node.finished and log[-1] == ("done",)
    assert [e[1] for e in log if e[0] == "diag"] == list(range(len(node.ticks)))
