"""The plant node's barrier over the in-memory bus: timeouts count from when a tick began."""

from __future__ import annotations

import numpy as np

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Start
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.plant.node import PlantNode, Schedule
from diffmas.plant.world import PlantParams
from tests.handshake import join


def _plant(realtime: bool = False) -> tuple[PlantNode, MemoryHub, Keys]:
    keys = Keys("t")
    hub = MemoryHub()
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), np.array([[0.5, 0.5]]), Schedule(30, 10, 10),
                     barrier_timeout=5.0, realtime=realtime)
    bus = join(hub, keys, [0])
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

    from diffmas.bus.messages import Status

    keys, hub = Keys("order"), MemoryHub()
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), agents, Schedule(n_steps, 10, 10), barrier_timeout=5.0)
    obs, log = join(hub, keys, range(len(agents))), []
    obs.subscribe(keys.status, lambda k, p: log.append(("status", codec.decode(Status, p).t[-1])))
    obs.subscribe(keys.diag_comm, lambda k, p: log.append(("diag", json.loads(p)["tick"])))
    obs.subscribe(keys.done, lambda k, p: log.append(("done",)))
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


def _cmd(tick: int, agent: int = 0, heard: int = 0) -> bytes:
    """A command for tick ``tick`` of ``_plant``'s schedule (ticks at steps 10, 20), its t exact."""
    from diffmas.bus.messages import Command

    return codec.encode(Command(tick=tick, t=(10 + 10 * tick) * PlantParams().dt, agent=agent, acceleration=(0.0, 0.0), spray=0.0,
                                target=(0.5, 0.5), cell_size=0, heard=heard, known=(), known_seq=()))


def test_lockstep_takes_one_command_per_live_agent_for_the_current_tick():
    node, hub, keys = _plant()
    bus = MemoryBus(hub)
    for key, payload in ((keys.cmd(0), _cmd(1)), (keys.cmd(1), _cmd(0)), (keys.cmd(0), _cmd(0, agent=1))):
        bus.publish(key, payload)  # another tick; another agent's key; an agent that is not in the run
    hub.run()
    assert node.rejects.total == 3 and node.tick == 0 and node.core.step == 10
    bus.publish(keys.cmd(0), _cmd(0, heard=2))
    bus.publish(keys.cmd(0), _cmd(0))  # tick 0 is over once the first is in: this one is for a past tick
    hub.run()
    assert node.tick == 1 and node.core.step == 20 and node.rejects.total == 4
    bus.publish(keys.cmd(0), _cmd(1))
    hub.run()
    assert node.finished and node.core.step == 30 and node.ledger.totals().heard == {"0": 2}


def test_realtime_holds_a_late_command_and_counts_it():
    node, hub, keys = _plant(realtime=True)
    bus = MemoryBus(hub)
    node.poll(100.0)
    node.poll(100.0 + 21 * 0.002)  # tick 1 began at step 20
    assert node.tick == 1
    bus.publish(keys.cmd(0), _cmd(2))  # the future: refused
    bus.publish(keys.cmd(0), _cmd(0, heard=5))  # tick 0's, after tick 1 began: late, held
    bus.publish(keys.cmd(0), _cmd(0))  # the same tick again: refused
    hub.run()
    assert node.rejects.total == 2 and node.ledger.late_commands == 1 and node.ledger.tick_heard == 5
    bus.publish(keys.cmd(0), _cmd(1))
    hub.run()
    assert node.ledger.late_commands == 1 and node.ledger.record is not None and 0 in node.ledger.record.cmds
    node.poll(100.0 + 31 * 0.002)
    assert node.finished and node.ledger.totals().heard == {"0": 0}  # tick 0 was accounted without its command
