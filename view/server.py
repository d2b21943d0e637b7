"""The Foxglove WebSocket server of a view: the Foxglove SDK's, channels named as in a recording.

Channels (JSON messages, JSON Schemas):

- the derived views (``foxglove/field``, ``foxglove/scene``, ...; :data:`diffmas.recorder.foxglove.VIEWS`),
  advertised when the server starts;
- every bus key of the run (``diffmas/<run>/...``), advertised when its first message
  arrives, with the schema a recording gives it (:func:`diffmas.recorder.messages.bus_schema`).

Every message's log time is its simulated time (ns), and the server (capability
``time``) tells clients the latest simulated time, so Foxglove's clock, its plots and
its 3D panel follow the run's own time whether it is live or replayed.

Slow clients: the SDK keeps, per client, an outbox of at most :data:`BACKLOG` data
messages and drops the oldest when it is full (``message_backlog_size``); logging never
waits for a client.  The SDK's Python API says neither which client is slow nor what
its outbox dropped (a client is known by its id alone: no sink id to log to it apart,
no outbox figures), so the server watches the clients' connections in the kernel
(:class:`Connections`): a connection with at least :data:`BACKLOGGED` bytes unsent or
unacknowledged in its send queue is a client that does not read as fast as it is sent
to; every view frame handed over while it is counts as dropped for that client (its
writer is stalled: the frame goes into its full outbox, which keeps its newest
messages and drops the older).  Counted per connection (client address), reported at
the end (:meth:`ViewServer.summary`).  Garbage from a client (not JSON, unknown
operations, bad subscriptions) is answered and ignored by the SDK; nothing a client
sends reaches the node.

Import it only in the process that serves: :func:`foxglove.start_server` starts the
SDK's threads (never in a process that will fork).
"""

from __future__ import annotations

import fcntl
import os
import socket
import struct
import termios
import threading
import time
from typing import Any

import foxglove
from foxglove.websocket import Capability, ServerListener

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.recorder.foxglove import VIEWS, schema_bytes
from diffmas.recorder.messages import bus_schema, type_for_key
from diffmas.recorder.writer import CHANNEL_ORIGIN
from diffmas.view.address import Address

BACKLOG = 256
"""Data messages the SDK buffers per client before it drops that client's oldest."""
BACKLOGGED = 1 << 20
"""Bytes in a client connection's kernel send queue from which the client is slow: a
mebibyte not yet taken (a client that reads keeps it near empty on loopback, a moment's
scene at most; one that stops fills it to its send buffer, which grows to megabytes)."""
CHECK_S = 0.25
"""Wall seconds between looks at the clients' connections."""


class Connections:
    """This process's TCP connections to its local ``port`` (the server's clients), looked
    up by file descriptor: peer ``host:port`` → bytes in the kernel's send queue (unsent
    or unacknowledged: Linux's SIOCOUTQ).  The server's sockets are the SDK's; they are
    only looked at (never dup'ed: a duplicate would keep a closed connection open)."""

    def __init__(self, port: int, fd_dir: str = "/proc/self/fd") -> None:
        self.port = port
        self.fd_dir = fd_dir
        self._known: dict[str, str | None] = {}
        """Socket (``socket:[inode]``) → its peer if it is a connection to ``port``, else None."""

    def queued(self) -> dict[str, int]:
        out: dict[str, int] = {}
        try:
            fds = os.listdir(self.fd_dir)
        except OSError:
            return out
        seen: dict[str, str | None] = {}
        for name in fds:
            try:
                link = os.readlink(f"{self.fd_dir}/{name}")
            except OSError:
                continue
            if not link.startswith("socket:"):
                continue
            fd = int(name)
            peer = self._known[link] if link in self._known else self._peer(fd)
            seen[link] = peer
            if peer is not None:
                try:
                    out[peer] = struct.unpack("i", fcntl.ioctl(fd, termios.TIOCOUTQ, b"\0\0\0\0"))[0]
                except OSError:
                    continue
        self._known = seen  # forget the sockets that closed
        return out

    def _peer(self, fd: int) -> str | None:
        try:
            s = socket.socket(fileno=fd)
        except OSError:
            return None
        try:
            if s.type != socket.SOCK_STREAM or s.family not in (socket.AF_INET, socket.AF_INET6):
                return None
            if s.getsockname()[1] != self.port:
                return None
            host, port = s.getpeername()[:2]
            return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
        except OSError:  # not connected (the listening socket), or gone
            return None
        finally:
            s.detach()  # the descriptor stays the SDK's


class _Listener(ServerListener):
    """The SDK's server listener: who is connected, who subscribed to what."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.clients: set[int] = set()
        """Clients that ever subscribed."""
        self.subscriptions: dict[int, set[int]] = {}
        """Client id → channel ids it is subscribed to now."""
        self.most = 0
        """Most clients subscribed at once."""

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.clients.add(client.id)
            self.subscriptions.setdefault(client.id, set()).add(channel.id)
            self.most = max(self.most, sum(1 for s in self.subscriptions.values() if s))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subscriptions.get(client.id, set()).discard(channel.id)


class ViewServer:
    """A running Foxglove WebSocket server for one run's keys (``addr`` must be free)."""

    def __init__(self, addr: Address, keys: Keys, name: str = "diffmas", backlog: int = BACKLOG) -> None:
        self.keys = keys
        self.context = foxglove.Context()
        self.listener = _Listener()
        self.server = foxglove.start_server(name=name, host=addr.host, port=addr.port, context=self.context,
                                            server_listener=self.listener, capabilities=[Capability.Time],
                                            message_backlog_size=backlog)
        self.addr = Address(addr.host, self.server.port)
        self._channels: dict[str, Any] = {}
        self.sent: dict[str, int] = {}
        """Topic → messages handed to the SDK for at least one subscribed client."""
        self._view_ids = {self._channel(topic, *schema_bytes(topic)).id() for topic in VIEWS}
        self.latest_ns = 0
        self.slow: dict[str, int] = {}
        """Client connection (peer ``host:port``) → view frames handed over while it was backlogged."""
        self._slow_now: list[str] = []
        self._checked = 0.0
        self.connections = Connections(self.addr.port)

    def _channel(self, topic: str, name: str, schema: bytes) -> Any:
        origin = "derived" if topic in VIEWS else "bus"  # as a recording's channel metadata says
        ch = foxglove.Channel(topic, schema=foxglove.Schema(name=name, encoding=codec.SCHEMA_ENCODING, data=schema),
                              message_encoding=codec.ENCODING, context=self.context,
                              metadata={CHANNEL_ORIGIN: origin})
        self._channels[topic] = ch
        self.sent[topic] = 0
        return ch

    def log(self, topic: str, payload: bytes, sim_ns: int) -> None:
        """Hand one message to every client subscribed to ``topic`` (never waits)."""
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channel(topic, *bus_schema(type_for_key(self.keys, topic)))
        base = ch.base
        if base.has_sinks():  # someone subscribed: else there is nothing to hand over
            base.log(payload, sim_ns)
            self.sent[topic] += 1
            if self._slow_now and topic in VIEWS:
                for peer in self._slow_now:
                    self.slow[peer] += 1

    def check_clients(self, now: float | None = None) -> list[str]:
        """The clients backlogged now (peer ``host:port``), looked at every :data:`CHECK_S` s."""
        now = time.monotonic() if now is None else now
        if now - self._checked >= CHECK_S:
            self._checked = now
            self._slow_now = [peer for peer, queued in self.connections.queued().items() if queued >= BACKLOGGED]
            for peer in self._slow_now:
                self.slow.setdefault(peer, 0)
        return self._slow_now

    def watched(self) -> tuple[bool, bool]:
        """(whether a client is subscribed to any channel, to any view channel)."""
        with self.listener.lock:
            subscribed = set().union(*self.listener.subscriptions.values())
        if subscribed:
            self.check_clients()
        else:
            self._slow_now = []
        return bool(subscribed), not subscribed.isdisjoint(self._view_ids)

    def tell_time(self, sim_ns: int) -> None:
        """Move the clients' clock to simulated time ``sim_ns`` (if it moved forward)."""
        if sim_ns > self.latest_ns:
            self.latest_ns = sim_ns
            self.server.broadcast_time(sim_ns)

    def clear_session(self) -> None:
        """Tell clients to forget what they hold (a replay starts again: time goes back)."""
        self.latest_ns = 0
        self.server.clear_session()

    def status(self, text: str, warning: bool = False) -> None:
        """A line in the clients' problems panel (e.g. "the run is over")."""
        level = foxglove.StatusLevel.Warning if warning else foxglove.StatusLevel.Info
        self.server.publish_status(text, level, "diffmas")

    def summary(self) -> dict[str, Any]:
        with self.listener.lock:
            clients, most = len(self.listener.clients), self.listener.most
        return {"clients": clients, "most_at_once": most, "sent": sum(self.sent.values()),
                "sent_views": {t: n for t, n in self.sent.items() if t in VIEWS}, "slow": dict(self.slow)}

    def stop(self) -> None:
        self.server.stop()
