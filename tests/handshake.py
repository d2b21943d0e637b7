"""The agents' side of the handshake for tests that drive a plant node over the memory bus."""

from __future__ import annotations

from collections.abc import Iterable

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import PROTOCOL_VERSION, Hello
from diffmas.bus.transport import MemoryBus, MemoryHub


def join(hub: MemoryHub, keys: Keys, robots: Iterable[int], pid: int = 1) -> MemoryBus:
    """Say Hello for each of ``robots``, deliver (the plant welcomes them), then declare
    their ``ready`` tokens, as an agent process's runner does; the bus that did it."""
    bus, robots = MemoryBus(hub), list(robots)
    for i in robots:
        bus.publish(keys.hello(i), codec.encode(Hello(agent=i, protocol=PROTOCOL_VERSION, name="test")))
    hub.run(10_000)
    for i in robots:
        bus.declare_token(keys.ready("agent", i, pid))
    return bus
