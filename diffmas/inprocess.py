"""The whole closed loop in one process over the in-memory bus (``run --inprocess``).

The same node classes as the distributed run, wired to one :class:`MemoryHub`;
delivery is FIFO, so the run is deterministic and equals the multi-process run.
"""

from __future__ import annotations

from agents.node import AgentNode
from bus import codec
from bus.keys import Keys
from bus.messages import Start
from bus.transport import MemoryBus, MemoryHub

from .assembly import Assembly
from .collector import Collector, RunResult


def run_inprocess(a: Assembly, run_id: str = "inprocess", max_messages: int = 50_000_000) -> RunResult:
    keys = Keys(run_id)
    hub = MemoryHub()
    collector = Collector(MemoryBus(hub), keys)
    plant = a.plant_node(MemoryBus(hub), keys)
    agents = [AgentNode(MemoryBus(hub), keys, i, a.control, a.sensors_xy) for i in range(a.n_agents)]
    launcher = MemoryBus(hub)
    for i in range(a.n_agents):
        launcher.declare_token(keys.ready("agent", i))
    launcher.publish(keys.start, codec.encode(Start(expect=tuple(f"agent/{i}" for i in range(a.n_agents)),
                                                    wall_time=0.0)))
    hub.run(max_messages)
    if not collector.result.complete:
        raise RuntimeError(f"in-process run stalled at tick {plant.tick} after {hub.delivered} messages")
    del agents
    return collector.result
