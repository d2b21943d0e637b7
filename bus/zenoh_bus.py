"""The bus over a real Zenoh session (same interface as :class:`diffmas.bus.transport.MemoryBus`).

Zenoh calls subscriber callbacks on its own threads.  By default (``inline``) the
callback runs the node's handler right there, under the bus lock, so node logic is
still serialised; queuing each sample for the main thread instead would cost two more
thread wake-ups per message, a large share of an agent's CPU per tick.
Timers (``poll``) run on the main thread under the same lock (:meth:`ZenohBus.locked`).
Every publisher is reliable with congestion control BLOCK: on this bus a loss is a
bug; simulated loss is injected by the channel models, never by the transport.
Publishers are not ``express``: letting Zenoh batch what is queued together saves the
router CPU per tick.
"""

from __future__ import annotations

import operator
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import TypeVar

import zenoh

from diffmas.bus.attachment import ATTACHMENT, TIMED
from diffmas.bus.transport import Handler, TokenHandler

_V = TypeVar("_V", bytes, bool)
"""What a handler is given: a sample's payload, or whether a token appeared."""

_TOKEN = object()
CLOSE_WAIT_S = 1.0
"""How long :meth:`ZenohBus.close` waits for a running handler before closing anyway (s)."""
Received = tuple[str, bytes, "bytes | None", int]
"""One sample taken from an :class:`Inbox`: (key, payload, attachment bytes or None,
wall time it was taken, ns since the epoch)."""


_KEY, _PAYLOAD, _ATTACHED = (operator.attrgetter(f) for f in ("key_expr", "payload", "attachment"))
_TO_BYTES = zenoh.ZBytes.to_bytes
Columns = tuple[list[str], list[bytes], "list[bytes | None]", list[int]]
"""Samples taken from an :class:`Inbox` as columns: keys, payloads, attachments, times."""


class Inbox:
    """The queue of one :meth:`ZenohBus.subscribe_inbox` subscriber (any one thread)."""

    def __init__(self, subscriber: zenoh.Subscriber) -> None:
        self._try_recv = subscriber.try_recv

    def take_columns(self, limit: int) -> Columns:
        """Up to ``limit`` queued samples, oldest first, without waiting, as columns (one
        list per field: no tuple per sample, and a batch consumer reads whole columns).

        Each sample's time is read as it is taken off the queue (the receive time as
        Python sees it; a clock read is much cheaper than reading a sample's fields).
        The loop does only that; the fields are read after it, column by column, by
        C-level ``map``, which is cheaper per sample than reading them in the loop
        (``bench/bench_recorder.py`` measures the recorder's cost per message).
        """
        samples: list[zenoh.Sample] = []
        times: list[int] = []
        keep, stamp, try_recv, now = samples.append, times.append, self._try_recv, time.time_ns
        for _ in range(limit):
            sample = try_recv()
            if sample is None:
                break
            keep(sample)
            stamp(now())
        keys = list(map(str, map(_KEY, samples)))
        payloads = list(map(_TO_BYTES, map(_PAYLOAD, samples)))
        attached: list[zenoh.ZBytes | None] = list(map(_ATTACHED, samples))
        atts: list[bytes | None]
        try:
            # The fast path: every sample attached; a None raises TypeError (the fallback).
            atts = list(map(_TO_BYTES, attached))  # type: ignore[arg-type]
        except TypeError:  # some without an attachment
            atts = [a.to_bytes() if a is not None else None for a in attached]
        return keys, payloads, atts, times

    def take(self, limit: int) -> list[Received]:
        """Up to ``limit`` queued samples, oldest first, without waiting."""
        return list(zip(*self.take_columns(limit)))


class ZenohBus:
    """A node's bus over one Zenoh session (the session is opened by the caller)."""

    def __init__(self, session: zenoh.Session, inline: bool = True, wake_on_message: bool = True) -> None:
        """``wake_on_message``: inline, wake :meth:`dispatch` after every handler; a node
        whose main thread only runs timers turns it off (one thread wake-up less per
        message)."""
        self.session = session
        self.inline = inline
        self.wake_on_message = wake_on_message
        self._lock = threading.RLock()
        self._event = threading.Event()
        # Each handler is queued with the value of its own kind (Handler or TokenHandler).
        self._queue: queue.SimpleQueue[tuple[Callable[..., None], str, bytes | bool]] = queue.SimpleQueue()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._keep: list[object] = []  # subscribers and tokens live as long as the bus
        # Unless unsubscribed: by key expression, each with the handler it was made for.
        self._subs: dict[str, list[tuple[Handler, zenoh.Subscriber]]] = {}
        self.pub_id = int.from_bytes(os.urandom(8), "little")
        """This bus's publisher id, carried in every message's attachment."""
        self._seq: dict[str, int] = {}
        self.error: str | None = None
        """The first exception a handler raised on a Zenoh thread (inline mode)."""
        self._closed = False

    def publisher(self, key: str) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                express=False,
            )
            self._pubs[key] = pub
        return pub

    def publish(self, key: str, payload: bytes, t: float | None = None) -> None:
        """Send ``payload`` on ``key`` (reliable, blocking on congestion, in order per key).

        A publisher is declared for a key from its second message on: a declared
        publisher sends the router an interest in the key's subscribers, which the
        router keeps and matches against every subscriber declared after it.  With N
        agents, the keys sent once (each robot's hello and its welcome, the end-of-run
        reports) made that O(N) interests, each matched against the run's O(N)
        subscribers.  The first message goes by the session, with the same QoS and
        through the same link, so it still arrives before the ones that follow.
        """
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        att = ATTACHMENT.pack(self.pub_id, seq) if t is None else TIMED.pack(self.pub_id, seq, t)
        if seq == 0 and key not in self._pubs:
            self.session.put(key, payload, attachment=att, congestion_control=zenoh.CongestionControl.BLOCK,
                             express=False)
        else:
            self.publisher(key).put(payload, attachment=att)

    def subscribe_inbox(self, keyexpr: str, capacity: int = 4096) -> Inbox:
        """Queue every sample on ``keyexpr`` for the caller's own thread to take.

        The queue is Zenoh's bounded FIFO channel: Zenoh's thread only pushes (no
        Python, no GIL), and when the queue is full it waits, which back-pressures
        BLOCK publishers instead of dropping.  A thread draining it costs about as much
        CPU per message as a callback that only counts (``bench/bench_recorder.py``
        runs both shapes side by side).
        """
        sub = self.session.declare_subscriber(keyexpr, zenoh.handlers.FifoChannel(capacity))
        self._keep.append(sub)
        return Inbox(sub)

    def subscribe_ring(self, keyexpr: str, capacity: int = 65536) -> Inbox:
        """Queue samples on ``keyexpr`` for the caller's thread, lossy: Zenoh's ring
        channel, which drops the oldest sample when it is full and never waits, so an
        observer that falls behind (a live view) cannot back-pressure any publisher."""
        sub = self.session.declare_subscriber(keyexpr, zenoh.handlers.RingChannel(capacity))
        self._keep.append(sub)
        return Inbox(sub)

    def wake(self) -> None:
        """Make a waiting :meth:`dispatch` return now."""
        self._event.set()

    def locked(self) -> AbstractContextManager[bool]:
        """Hold the lock that serialises every handler (for work on the main thread)."""
        return self._lock

    def _deliver(self, handler: Callable[[str, _V], None], key: str, value: _V) -> None:
        if self.inline:
            with self._lock:
                if self._closed:  # closing: a handler must not publish on a publisher being undeclared
                    return
                try:
                    handler(key, value)
                except Exception:  # a bug in a node: surface it on the node's thread
                    if self.error is None:
                        self.error = f"handler for {key} failed:\n{traceback.format_exc()}"
                    self._event.set()
                    return
            if self.wake_on_message:
                self._event.set()
        else:
            self._queue.put((handler, key, value))

    def subscribe(self, keyexpr: str, handler: Handler) -> None:
        deliver = self._deliver

        def on_sample(sample: zenoh.Sample) -> None:
            deliver(handler, str(sample.key_expr), sample.payload.to_bytes())

        sub = self.session.declare_subscriber(keyexpr, on_sample)
        self._keep.append(sub)
        self._subs.setdefault(keyexpr, []).append((handler, sub))

    def unsubscribe(self, keyexpr: str, handler: Handler) -> None:
        subs = self._subs.get(keyexpr, [])
        for h, sub in [s for s in subs if s[0] == handler]:
            subs.remove((h, sub))
            self._keep.remove(sub)
            sub.undeclare()
        if not subs:
            self._subs.pop(keyexpr, None)

    def watch_tokens(self, keyexpr: str, handler: TokenHandler) -> None:
        deliver = self._deliver

        def on_token(sample: zenoh.Sample) -> None:
            deliver(handler, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._keep.append(
            self.session.liveliness().declare_subscriber(keyexpr, on_token, history=True)
        )

    def declare_token(self, key: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(key))

    def dispatch(self, timeout: float | None = None) -> int:
        """Deliver everything queued; block up to ``timeout`` s for the first item.

        Inline, handlers already ran: wait up to ``timeout`` s for one to have run.
        """
        if self.inline:
            fired = self._event.wait(timeout) if timeout else self._event.is_set()
            self._event.clear()
            return int(fired)
        n = 0
        try:
            item = self._queue.get(timeout=timeout) if timeout else self._queue.get_nowait()
        except queue.Empty:
            return 0
        while True:
            handler, key, payload = item
            handler(key, payload)
            n += 1
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return n

    def close(self) -> None:
        """Undeclare everything and close the session.

        Handlers may be running on Zenoh's threads while the node's thread closes (e.g.
        on a signal mid-run): no handler starts once closing has begun, and publishers
        are undeclared under the handlers' lock, never while one of them publishes.
        """
        # A handler blocked in a put (BLOCK: a peer that stopped reading) would hold the
        # lock indefinitely: wait a bounded time for it, then close regardless.
        locked = self._lock.acquire(timeout=CLOSE_WAIT_S)
        self._closed = True
        if locked:
            self._lock.release()
        for obj in reversed(self._keep):
            undeclare: Callable[[], None] | None = getattr(obj, "undeclare", None)
            if undeclare is not None:
                try:
                    undeclare()
                except (zenoh.ZError, RuntimeError):
                    pass
        self._keep.clear()
        if self._lock.acquire(timeout=CLOSE_WAIT_S):
            try:
                for pub in self._pubs.values():
                    try:
                        pub.undeclare()
                    except (zenoh.ZError, RuntimeError):  # RuntimeError: in use on another thread
                        pass
                self._pubs.clear()
            finally:
                self._lock.release()
        self.session.close()


def open_bus(config: zenoh.Config) -> ZenohBus:
    return ZenohBus(zenoh.open(config))
