"""What the plant tells a robot on its ``notice`` key, over the in-memory bus: a command
refused (why, once per tick) and the robot dropped (barrier timeout, lost liveliness,
controller fault)."""

from __future__ import annotations

import numpy as np

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Command, Fault, Notice, Start
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.plant.node import PlantNode, Schedule
from diffmas.plant.world import PlantParams
from tests.handshake import join

DT = PlantParams().dt


def _plant(n: int = 2) -> tuple[PlantNode, MemoryBus, Keys, list[Notice], MemoryHub]:
    """A started lockstep plant of ``n`` robots (ticks at steps 10 and 20 of 30) and the notices it sends."""
    keys, hub = Keys("notice"), MemoryHub()
    xy = np.array([[0.25 + 0.5 * i / n, 0.5] for i in range(n)])
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), xy, Schedule(30, 10, 10), barrier_timeout=5.0)
    notices: list[Notice] = []
    bus = join(hub, keys, range(n))
    bus.subscribe(keys.all_notices, lambda k, p: notices.append(codec.decode(Notice, p)))
    bus.publish(keys.start, codec.encode(Start(expect=tuple(f"agent/{i}" for i in range(n)), wall_time=0.0)))
    hub.run()
    assert node.started and node.tick == 0
    return node, bus, keys, notices, hub


def _cmd(tick: int, agent: int, t: float) -> bytes:
    return codec.encode(Command(tick=tick, t=t, agent=agent, acceleration=(0.0, 0.0), spray=0.0,
                                target=(0.5, 0.5), cell_size=0, heard=0, known=(), known_seq=()))


def test_a_command_whose_t_is_not_its_ticks_time_is_refused_and_told():
    node, bus, keys, notices, hub = _plant()
    exact = node.tick_time(0)
    assert exact == 10 * DT
    for t in (exact + 1e-12, 0.0, exact * 2):
        bus.publish(keys.cmd(0), _cmd(0, 0, t))
    hub.run()
    assert node.rejects.total == 3 and node.tick == 0  # not taken: the tick still waits for robot 0
    (n,) = notices  # one notice per robot per tick
    assert (n.agent, n.tick, n.kind) == (0, 0, "refused")
    assert "is not tick 0's time" in n.reason and repr(exact) in n.reason, n.reason
    for i in (0, 1):
        bus.publish(keys.cmd(i), _cmd(0, i, exact))
    hub.run()
    assert node.tick == 1 and node.rejects.total == 3


def test_an_undecodable_command_is_refused_and_told():
    node, bus, keys, notices, hub = _plant()
    bus.publish(keys.cmd(1), b'{"tick": 0}')
    bus.publish(keys.cmd(7), b"junk")  # no robot of the run: counted, nobody told
    hub.run()
    assert node.rejects.total == 2
    assert [(n.agent, n.kind) for n in notices] == [(1, "refused")] and "does not decode" in notices[0].reason


def test_each_drop_is_told_with_its_cause():
    node, bus, keys, notices, hub = _plant(3)
    node.poll(100.0)
    bus.publish(keys.cmd(1), _cmd(0, 1, node.tick_time(0)))
    bus.publish(keys.cmd(2), _cmd(0, 2, node.tick_time(0)))
    hub.run()
    node.poll(105.5)  # robot 0 never answered tick 0
    hub.run()
    bus.undeclare_token(keys.ready("agent", 2, 1))  # robot 2's process is gone
    hub.run()
    assert [(n.agent, n.tick, n.kind, n.reason) for n in notices] == [
        (0, 0, "dropped", "barrier timeout"), (2, 1, "dropped", "lost liveliness")]
    assert notices[0].t == 10 * DT
    bus.publish(keys.fault(1), codec.encode(Fault(agent=1, tick=1, t=node.tick_time(1), error="ZeroDivisionError: x")))
    hub.run()
    assert notices[-1].agent == 1 and notices[-1].kind == "dropped"
    assert notices[-1].reason == "controller fault: ZeroDivisionError: x" and node.finished


def test_robots_leaving_after_done_are_not_dropped():
    node, bus, keys, notices, hub = _plant()
    for tick in (0, 1):
        for i in (0, 1):
            bus.publish(keys.cmd(i), _cmd(tick, i, node.tick_time(tick)))
        hub.run()
    assert node.finished and notices == []
    for i in (0, 1):  # their processes end once Done is out
        bus.undeclare_token(keys.ready("agent", i, 1))
    hub.run()
    assert notices == [] and node.ledger.dropped.tick == {}
