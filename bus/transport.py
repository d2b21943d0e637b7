"""The bus interface every node is written against, and the in-memory bus.

Nodes are event driven: they ``subscribe`` handlers and ``publish`` bytes; whoever
runs them calls :meth:`Bus.dispatch` to deliver what has arrived, on one thread, so
node logic never needs a lock.  :class:`MemoryBus` runs a whole closed loop in one
process (fast, deterministic tests and ``diffmas run --inprocess``); the Zenoh bus
(:mod:`bus.zenoh_bus`) has the same interface over real sessions.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Protocol

import zenoh

Handler = Callable[[str, bytes], None]
"""Called with (key, payload) for each message delivered."""
TokenHandler = Callable[[str, bool], None]
"""Called with (token key, alive) when a liveliness token appears or goes."""


class Bus(Protocol):
    """What a node may do with the bus."""

    def publish(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, keyexpr: str, handler: Handler) -> None: ...

    def watch_tokens(self, keyexpr: str, handler: TokenHandler) -> None: ...

    def declare_token(self, key: str) -> None: ...

    def dispatch(self, timeout: float | None = None) -> int:
        """Deliver pending messages; wait up to ``timeout`` s for the first one.

        Returns how many were delivered.
        """
        ...


def matches(keyexpr: str, key: str) -> bool:
    """Whether concrete ``key`` matches ``keyexpr`` (Zenoh's own semantics)."""
    return zenoh.KeyExpr(keyexpr).intersects(zenoh.KeyExpr(key))


@dataclass
class MemoryHub:
    """The shared medium of in-memory buses: one FIFO of everything published."""

    queue: deque[tuple[str, bytes]] = field(default_factory=deque)
    subs: list[tuple[str, Handler]] = field(default_factory=list)
    watchers: list[tuple[str, TokenHandler]] = field(default_factory=list)
    tokens: set[str] = field(default_factory=set)
    _route: dict[str, list[Handler]] = field(default_factory=dict)
    delivered: int = 0

    def route(self, key: str) -> list[Handler]:
        # Cache the handlers per concrete key: matching is the hot path.
        hit = self._route.get(key)
        if hit is None:
            hit = [h for expr, h in self.subs if matches(expr, key)]
            self._route[key] = hit
        return hit

    def run(self, max_messages: int = 100_000_000) -> int:
        """Deliver until the queue is empty (bounded by ``max_messages``)."""
        n = 0
        while self.queue and n < max_messages:
            key, payload = self.queue.popleft()
            for handler in self.route(key):
                handler(key, payload)
            n += 1
        self.delivered += n
        return n


class MemoryBus:
    """A node's view of a :class:`MemoryHub` (same interface as the Zenoh bus)."""

    def __init__(self, hub: MemoryHub) -> None:
        self.hub = hub

    def publish(self, key: str, payload: bytes) -> None:
        self.hub.queue.append((key, bytes(payload)))

    def subscribe(self, keyexpr: str, handler: Handler) -> None:
        self.hub.subs.append((keyexpr, handler))
        self.hub._route.clear()

    def watch_tokens(self, keyexpr: str, handler: TokenHandler) -> None:
        self.hub.watchers.append((keyexpr, handler))
        for key in sorted(self.hub.tokens):
            if matches(keyexpr, key):
                handler(key, True)

    def declare_token(self, key: str) -> None:
        self.hub.tokens.add(key)
        for expr, handler in list(self.hub.watchers):
            if matches(expr, key):
                handler(key, True)

    def undeclare_token(self, key: str) -> None:
        self.hub.tokens.discard(key)
        for expr, handler in list(self.hub.watchers):
            if matches(expr, key):
                handler(key, False)

    def dispatch(self, timeout: float | None = None) -> int:
        return self.hub.run()
