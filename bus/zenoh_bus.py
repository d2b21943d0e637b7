"""The bus over a real Zenoh session (same interface as :class:`bus.transport.MemoryBus`).

Zenoh calls subscriber callbacks on its own threads; they only enqueue.  The node's
thread calls :meth:`ZenohBus.dispatch`, so node logic stays single-threaded.
Every publisher is reliable with congestion control BLOCK: on this bus a loss is a
bug; simulated loss is injected by the channel models, never by the transport.
"""

from __future__ import annotations

import queue
from typing import Callable

import zenoh

from .transport import Handler, TokenHandler

_TOKEN = object()


class ZenohBus:
    """A node's bus over one Zenoh session (the session is opened by the caller)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._queue: queue.SimpleQueue[tuple[object, str, bytes | bool]] = queue.SimpleQueue()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._keep: list[object] = []  # subscribers and tokens live as long as the bus

    def publisher(self, key: str) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                express=True,
            )
            self._pubs[key] = pub
        return pub

    def publish(self, key: str, payload: bytes) -> None:
        self.publisher(key).put(payload)

    def subscribe(self, keyexpr: str, handler: Handler) -> None:
        put = self._queue.put

        def on_sample(sample: zenoh.Sample) -> None:
            put((handler, str(sample.key_expr), sample.payload.to_bytes()))

        self._keep.append(self.session.declare_subscriber(keyexpr, on_sample))

    def watch_tokens(self, keyexpr: str, handler: TokenHandler) -> None:
        put = self._queue.put

        def on_token(sample: zenoh.Sample) -> None:
            put((handler, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._keep.append(
            self.session.liveliness().declare_subscriber(keyexpr, on_token, history=True)
        )

    def declare_token(self, key: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(key))

    def dispatch(self, timeout: float | None = None) -> int:
        """Deliver everything queued; block up to ``timeout`` s for the first item."""
        n = 0
        try:
            item = self._queue.get(timeout=timeout) if timeout else self._queue.get_nowait()
        except queue.Empty:
            return 0
        while True:
            handler, key, payload = item
            handler(key, payload)  # type: ignore[operator]
            n += 1
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return n

    def close(self) -> None:
        for obj in reversed(self._keep):
            undeclare: Callable[[], None] | None = getattr(obj, "undeclare", None)
            if undeclare is not None:
                try:
                    undeclare()
                except zenoh.ZError:
                    pass
        self._keep.clear()
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        self._pubs.clear()
        self.session.close()


def open_bus(config: zenoh.Config) -> ZenohBus:
    return ZenohBus(zenoh.open(config))
