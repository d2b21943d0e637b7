"""agents.node: one AgentTick in, one Command out — the agent's whole tick, on the in-memory bus."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np

from diffmas.agents.node import AgentNode
from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick, Command, pack_floats, pack_ids, pack_readings
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.runs.assembly import assemble
from diffmas.scenario.root import load_scenario

ROOT = Path(__file__).resolve().parents[2]
KEYS = Keys("an")
A = assemble(load_scenario(ROOT / "scenarios" / "paper" / "grouping-2x2-mobile.toml"))


class Watched(MemoryBus):
    """A MemoryBus that remembers what was subscribed to."""

    def __init__(self, hub: MemoryHub) -> None:
        super().__init__(hub)
        self.subscribed: list[str] = []

    def subscribe(self, keyexpr, handler) -> None:  # type: ignore[no-untyped-def]
        self.subscribed.append(keyexpr)
        super().subscribe(keyexpr, handler)


def _tick(tick: int, heard: list[tuple[int, int, float, float, float]], agent: int = 0) -> AgentTick:
    rows = np.array(heard, dtype=float).reshape(-1, 5)
    return AgentTick(tick=tick, t=0.4 + 0.2 * tick, agent=agent, position=(0.25, 0.25), velocity=(0.0, 0.0),
                     sensors=pack_readings(np.linspace(0.0, 1.0, len(A.sensors_xy))),
                     heard_from=pack_ids(rows[:, 0]), heard_seq=pack_ids(rows[:, 1]), heard_t=pack_floats(rows[:, 2]),
                     heard_position=pack_floats(rows[:, 3:]))


def _agent() -> tuple[MemoryHub, Watched, AgentNode, list[Command]]:
    hub = MemoryHub()
    bus = Watched(hub)
    node = AgentNode(bus, KEYS, 0, A.control, A.sensors_xy)
    got: list[Command] = []
    MemoryBus(hub).subscribe(KEYS.all_cmds, lambda k, p: got.append(codec.decode(Command, p)))
    return hub, bus, node, got


def test_the_agent_listens_to_its_own_tick_and_not_to_the_shared_one():
    _hub, bus, _node, _got = _agent()
    assert KEYS.agent_tick(0) in bus.subscribed and KEYS.tick not in bus.subscribed
    assert set(bus.subscribed) == {KEYS.agent_tick(0), KEYS.done, KEYS.welcome(0)}


def test_one_agent_tick_is_one_command_and_its_beacons_are_known():
    hub, _bus, node, got = _agent()
    feed = MemoryBus(hub)
    feed.publish(KEYS.agent_tick(0), codec.encode(_tick(0, [(1, 0, 0.4, 0.75, 0.25), (3, 0, 0.4, 0.75, 0.75)])))
    hub.run()
    (cmd,) = got
    assert (cmd.tick, cmd.agent, cmd.heard, cmd.known, cmd.known_seq) == (0, 0, 2, (1, 3), (0, 0))
    assert node.known.get(3) is not None and node.known.get(3).position == (0.75, 0.75)  # type: ignore[union-attr]
    # A late beacon (seq 0) never replaces a newer one (seq 1) of the same robot.
    feed.publish(KEYS.agent_tick(0), codec.encode(_tick(1, [(1, 1, 0.6, 0.7, 0.3), (3, 0, 0.4, 0.1, 0.1)])))
    hub.run()
    assert got[-1].known_seq == (1, 0) and node.known.get(3).position == (0.75, 0.75)  # type: ignore[union-attr]
    assert node.rejects.total == 0


def test_a_bad_agent_tick_is_counted_and_skipped_and_the_next_good_one_answered():
    hub, _bus, node, got = _agent()
    feed = MemoryBus(hub)
    good = _tick(0, [(1, 0, 0.4, 0.75, 0.25)])
    bad = [
        msgspec.structs.replace(good, heard_t=pack_floats(np.array([np.nan]))),  # not finite
        msgspec.structs.replace(good, heard_seq=b""),  # columns of different lengths
        msgspec.structs.replace(good, heard_position=good.heard_position[:-1]),  # not whole values
        msgspec.structs.replace(good, sensors=good.sensors[:-8]),  # readings of another mesh
        msgspec.structs.replace(good, agent=1),  # another robot's, on my key
    ]
    for msg in bad:
        feed.publish(KEYS.agent_tick(0), codec.encode(msg))
    feed.publish(KEYS.agent_tick(0), b'{"tick": 0, "t": NaN}')
    hub.run()
    assert got == [] and node.rejects.total == len(bad) + 1
    assert node.rejects.report().by_kind == {"agent/*/tick": len(bad) + 1}
    feed.publish(KEYS.agent_tick(0), codec.encode(good))
    feed.publish(KEYS.agent_tick(0), codec.encode(good))  # a repeat of an answered tick
    hub.run()
    assert [c.tick for c in got] == [0] and node.rejects.total == len(bad) + 2
