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
waits for a client.  The SDK does not report those drops, so the server counts what it
can see: clients, subscriptions, messages handed over per channel.  Garbage from a
client (not JSON, unknown operations, bad subscriptions) is answered and ignored by the
SDK; nothing a client sends reaches the node.

Import it only in the process that serves: :func:`foxglove.start_server` starts the
SDK's threads (never in a process that will fork).
"""

from __future__ import annotations

import threading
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

    def watched(self) -> tuple[bool, bool]:
        """(whether a client is subscribed to any channel, to any view channel)."""
        with self.listener.lock:
            subscribed = set().union(*self.listener.subscriptions.values())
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
                "sent_views": {t: n for t, n in self.sent.items() if t in VIEWS}}

    def stop(self) -> None:
        self.server.stop()
