"""The Foxglove WebSocket server of a view: the Foxglove SDK's, channels named as in a recording.

Channels (JSON messages, JSON Schemas):

- the derived views (``foxglove/field``, ``foxglove/scene``, ...; :data:`recorder.foxglove.VIEWS`),
  advertised when the server starts;
- every bus key of the run (``diffmas/<run>/...``), advertised when its first message
  arrives, with the schema a recording gives it (:func:`recorder.messages.bus_schema`).

Every message's log time is its simulated time (ns), and the server (capability
``time``) tells clients the latest simulated time, so Foxglove's clock, its plots and
its 3D panel follow the run's own time whether it is live or replayed.

Slow clients: the SDK keeps, per client, an outbox of at most :data:`BACKLOG` data
messages and drops the oldest when it is full (``message_backlog_size``); logging never
waits for a client.  The SDK's Python API says neither which client is slow nor what
its outbox dropped (a client is known by its id alone: no sink id to log to it apart,
no outbox figures), so the server watches the clients' connections in the kernel
(:func:`connections`): a connection with at least :data:`BACKLOGGED` bytes unsent or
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

import socket
import sys
import threading
import time
from typing import Any

import foxglove
from foxglove.websocket import Capability, ServerListener

from bus import codec
from bus.keys import Keys
from recorder.foxglove import VIEWS, schema_bytes
from recorder.messages import bus_schema, type_for_key
from recorder.writer import CHANNEL_ORIGIN

from .address import Address

BACKLOG = 256
"""Data messages the SDK buffers per client before it drops that client's oldest."""
BACKLOGGED = 262144
"""Bytes in a client connection's kernel send queue from which the client is slow (a
client that reads keeps it near empty on loopback; one that stops fills it to the
socket's send buffer, megabytes at most)."""
CHECK_S = 0.25
"""Wall seconds between looks at the clients' connections."""


def connections(port: int, tables: tuple[str, ...] = ("/proc/net/tcp", "/proc/net/tcp6")) -> dict[str, int]:
    """Established TCP connections to local ``port`` on this machine: peer ``host:port``
    → bytes in their send queue (unsent or unacknowledged; Linux's ``/proc/net/tcp``
    tables, one row per socket; none where there are no such tables)."""
    out: dict[str, int] = {}
    tail = f":{port:04X}"
    for table in tables:
        try:
            with open(table) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) > 4 and cols[3] == "01" and cols[1].endswith(tail):
                out[_peer(cols[2])] = int(cols[4].split(":")[0], 16)
    return out


def _peer(hex_addr: str) -> str:
    """``/proc/net/tcp``'s ``HEXIP:HEXPORT`` (the address in 32-bit host-order words) as ``host:port``."""
    ip_hex, port_hex = hex_addr.split(":")
    raw = b"".join(int(ip_hex[i:i + 8], 16).to_bytes(4, sys.byteorder) for i in range(0, len(ip_hex), 8))
    host = socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6, raw)
    return f"{host}:{int(port_hex, 16)}" if len(raw) == 4 else f"[{host}]:{int(port_hex, 16)}"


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
            self._slow_now = [peer for peer, queued in connections(self.addr.port).items() if queued >= BACKLOGGED]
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
