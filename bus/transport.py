"""The bus interface every node is written against, and the in-memory bus.

Nodes are event driven: they ``subscribe`` handlers and ``publish`` bytes; whoever
runs them calls :meth:`Bus.dispatch` to deliver what has arrived, on one thread, so
node logic never needs a lock.  :class:`MemoryBus` runs a whole closed loop in one
process (fast, deterministic tests and ``diffmas run --inprocess``); the Zenoh bus
(:mod:`diffmas.bus.zenoh_bus`) has the same interface over real sessions.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from diffmas.bus.keyexpr import intersects

Handler = Callable[[str, bytes], None]
"""Called with (key, payload) for each message delivered."""
TokenHandler = Callable[[str, bool], None]
"""Called with (token key, alive) when a liveliness token appears or goes."""


class Bus(Protocol):
    """What a node may do with the bus."""

    def publish(self, key: str, payload: bytes, t: float | None = None) -> None:
        """Send ``payload`` on ``key``; ``t``, the message's simulated time (s) when it has
        one, goes into the Zenoh attachment for the recorder (the payload says it too)."""
        ...

    def subscribe(self, keyexpr: str, handler: Handler) -> None: ...

    def unsubscribe(self, keyexpr: str, handler: Handler) -> None:
        """Undeclare the subscriptions this bus made on exactly ``keyexpr`` for ``handler``
        (compared with ``==``, so a bound method given again matches).  Only those: the
        nodes one process hosts share its bus, and may each subscribe the same key."""
        ...

    def watch_tokens(self, keyexpr: str, handler: TokenHandler) -> None: ...

    def declare_token(self, key: str) -> None: ...

    def dispatch(self, timeout: float | None = None) -> int:
        """Deliver pending messages; wait up to ``timeout`` s for the first one.

        Returns how many were delivered.
        """
        ...


def matches(keyexpr: str, key: str) -> bool:
    """Whether concrete ``key`` matches ``keyexpr``: Zenoh's own semantics
    (``zenoh.KeyExpr(keyexpr).intersects(key)``) in pure Python (:mod:`diffmas.bus.keyexpr`),
    so the in-memory bus never loads Zenoh's native extension.  :class:`ValueError` if
    either is not a valid key expression."""
    return intersects(keyexpr, key)


@dataclass
class MemoryHub:
    """The shared medium of in-memory buses: one FIFO of everything published."""

    queue: deque[tuple[str, bytes]] = field(default_factory=deque)
    subs: dict[str, list[tuple[int, Handler]]] = field(default_factory=dict)
    """Key expression → (subscription order, handler)."""
    watchers: list[tuple[str, TokenHandler]] = field(default_factory=list)
    tokens: set[str] = field(default_factory=set)
    _route: dict[str, list[Handler]] = field(default_factory=dict)
    _match: dict[tuple[str, str], bool] = field(default_factory=dict)
    _order: int = 0
    delivered: int = 0

    def add(self, keyexpr: str, handler: Handler) -> None:
        self.subs.setdefault(keyexpr, []).append((self._order, handler))
        self._order += 1
        self._route.clear()

    def remove(self, keyexpr: str, handlers: list[Handler]) -> None:
        # Identity, not equality: two buses may subscribe the same handler function.
        ids = {id(h) for h in handlers}
        left = [sub for sub in self.subs.get(keyexpr, []) if id(sub[1]) not in ids]
        if left:
            self.subs[keyexpr] = left
        else:
            self.subs.pop(keyexpr, None)
        self._route.clear()

    def route(self, key: str) -> list[Handler]:
        """The handlers of ``key``, in subscription order.

        Cached per concrete key (matching is the hot path), and whether an expression
        matches a key is memoised too: subscriptions that come and go (the keyed beacon
        transport) clear the first cache only.
        """
        hit = self._route.get(key)
        if hit is None:
            memo = self._match
            found: list[tuple[int, Handler]] = []
            for expr, handlers in self.subs.items():
                m = memo.get((expr, key))
                if m is None:
                    m = memo[(expr, key)] = matches(expr, key)
                if m:
                    found.extend(handlers)
            found.sort(key=lambda sub: sub[0])
            hit = self._route[key] = [h for _, h in found]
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
        self._mine: list[tuple[str, Handler]] = []

    def publish(self, key: str, payload: bytes, t: float | None = None) -> None:
        self.hub.queue.append((key, bytes(payload)))  # no attachments here: ``t`` is the payload's

    def subscribe(self, keyexpr: str, handler: Handler) -> None:
        self.hub.add(keyexpr, handler)
        self._mine.append((keyexpr, handler))

    def unsubscribe(self, keyexpr: str, handler: Handler) -> None:
        gone = [h for expr, h in self._mine if expr == keyexpr and h == handler]
        if gone:
            self._mine = [sub for sub in self._mine if not (sub[0] == keyexpr and sub[1] == handler)]
            self.hub.remove(keyexpr, gone)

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
