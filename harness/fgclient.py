"""A Foxglove WebSocket protocol (v1) client for the tests, on the ``websockets`` library.

It offers the subprotocols Foxglove itself offers: ``foxglove.sdk.v1`` (the name the
Foxglove SDK's server accepts) and ``foxglove.websocket.v1`` (the protocol's original
name; the messages are the same, ws-protocol's ``docs/spec.md``).  It reads the server's
JSON operations (``serverInfo``, ``advertise``, ``status``) and the binary ones:
message data (opcode 1: subscription id u32, log time u64, payload) and time (opcode 2).
Every wait is bounded.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
_DATA = struct.Struct("<BIQ")


@dataclass
class Received:
    server_info: dict[str, Any] | None = None
    sessions: list[str] = field(default_factory=list)
    """The sessionId of every serverInfo (a new one: the server told clients to reset)."""
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    """Channel id → the advertised channel (topic, encoding, schemaName, schema...)."""
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    """Topic → (log time ns, payload) in arrival order."""
    times: list[int] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class FoxgloveClient:
    """Connects, subscribes to topics by name as they are advertised, reads on a thread."""

    def __init__(self, url: str, topics: set[str] | None = None, timeout: float = 10.0) -> None:
        self.url = url
        self.want = topics
        """Topics to subscribe to (None: every advertised one)."""
        self.got = Received()
        self.lock = threading.Lock()
        self._subs: dict[int, str] = {}
        self._next = 1
        self.ws: ClientConnection = _connect(url, timeout)
        self.subprotocol = self.ws.subprotocol
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._text(json.loads(frame))
                else:
                    self._binary(frame)
        except ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def _text(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        with self.lock:
            if op == "serverInfo":
                self.got.server_info = msg
                self.got.sessions.append(str(msg.get("sessionId")))
            elif op == "advertise":
                fresh = []
                for ch in msg["channels"]:
                    self.got.channels[ch["id"]] = ch
                    if self.want is None or ch["topic"] in self.want:
                        sub = self._next
                        self._next += 1
                        self._subs[sub] = ch["topic"]
                        fresh.append({"id": sub, "channelId": ch["id"]})
            elif op == "status":
                self.got.statuses.append(msg)
                return
            else:
                return
        if op == "advertise" and fresh:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": fresh}))

    def _binary(self, frame: bytes) -> None:
        if frame[0] == 1:
            _, sub, log_ns = _DATA.unpack_from(frame)
            with self.lock:
                topic = self._subs.get(sub)
                if topic is None:
                    self.got.errors.append(f"data for unknown subscription {sub}")
                    return
                self.got.messages.setdefault(topic, []).append((log_ns, bytes(frame[_DATA.size:])))
        elif frame[0] == 2:
            with self.lock:
                self.got.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.got.messages.get(topic, []))

    def wait_for(self, topics: list[str], n: int = 1, timeout: float = 60.0) -> None:
        """Until every topic has ``n`` messages (AssertionError after ``timeout`` s)."""
        end = time.monotonic() + timeout
        while not all(self.count(t) >= n for t in topics):
            assert time.monotonic() < end, f"no {n} messages on {topics} within {timeout} s: " + \
                str({t: self.count(t) for t in topics})
            time.sleep(0.02)

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5.0)


def open_ws(url: str, **options: Any) -> ClientConnection:
    """A connection offering :data:`SUBPROTOCOLS` (entered as a context manager, which
    newer ``websockets`` want; the caller closes it)."""
    return connect(url, subprotocols=SUBPROTOCOLS, **options).__enter__()  # type: ignore[arg-type]


def _connect(url: str, timeout: float) -> ClientConnection:
    """Connect, retrying while the server is not up yet (bounded by ``timeout`` s)."""
    end = time.monotonic() + timeout
    while True:
        try:
            return open_ws(url, open_timeout=timeout, max_size=None, close_timeout=2.0)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.05)


def data_frames(topic_payloads: list[tuple[int, bytes]]) -> list[dict[str, Any]]:
    return [json.loads(p) for _, p in topic_payloads]


# --- what a client must have received from a diffmas view --------------------------

FIELD, SCENE, POLLUTION = "foxglove/field", "foxglove/scene", "foxglove/pollution"


def _inside(x: float, y: float, slack: float = 0.0) -> bool:
    return -slack <= x <= 1.0 + slack and -slack <= y <= 1.0 + slack


def check_views(got: Received, run_id: str, robots: int) -> dict[str, int]:
    """The protocol and the content: serverInfo; the views and the run's raw channels
    advertised with JSON Schemas; every message received valid against its channel's
    schema; each Grid's bytes as its fields say; every scene entity inside Ω = [0, 1]²;
    one sphere per live robot.  Returns messages received per topic."""
    import base64

    import jsonschema
    import numpy as np

    assert got.server_info is not None and got.server_info["op"] == "serverInfo"
    assert "time" in got.server_info["capabilities"], got.server_info
    by_topic = {ch["topic"]: ch for ch in got.channels.values()}
    from diffmas.bus.keys import Keys

    keys = Keys(run_id)
    for topic in (FIELD, SCENE, POLLUTION, keys.tick, keys.status):
        assert topic in by_topic, sorted(by_topic)
        ch = by_topic[topic]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema", ch
    assert by_topic[FIELD]["schemaName"] == "foxglove.Grid"
    assert by_topic[SCENE]["schemaName"] == "foxglove.SceneUpdate"
    assert by_topic[keys.tick]["schemaName"] == "diffmas.Tick"
    counts: dict[str, int] = {}
    for topic, msgs in got.messages.items():
        validator = jsonschema.Draft202012Validator(json.loads(by_topic[topic]["schema"]))
        step = max(1, len(msgs) // 40)  # a sample of each topic's messages (all for the views)
        for _, payload in (msgs if topic.startswith("foxglove/") else msgs[::step]):
            validator.validate(json.loads(payload))
        counts[topic] = len(msgs)
    assert counts.get(FIELD, 0) > 0 and counts.get(SCENE, 0) > 0, counts
    for _, payload in got.messages[FIELD]:
        g = json.loads(payload)
        data = base64.b64decode(g["data"])
        cols, stride = g["column_count"], g["cell_stride"]
        assert g["fields"] == [{"name": "concentration", "offset": 0, "type": 7}], g["fields"]  # one float32
        assert stride == 4 and g["row_stride"] == cols * stride, g
        assert len(data) % g["row_stride"] == 0 and len(data) // g["row_stride"] == cols  # a square mesh
        values = np.frombuffer(data, "<f4")
        assert np.isfinite(values).all() and (values >= 0).all()
        x0, y0 = g["pose"]["position"]["x"], g["pose"]["position"]["y"]
        assert _inside(x0, y0) and _inside(x0 + cols * g["cell_size"]["x"], y0 + cols * g["cell_size"]["y"])
    spheres = []
    for _, payload in got.messages[SCENE]:
        for e in json.loads(payload)["entities"]:
            for kind in ("spheres", "cubes", "texts"):
                for prim in e[kind]:
                    p = prim["pose"]["position"]
                    assert _inside(p["x"], p["y"], 0.05 if kind == "texts" else 0.0), (e["id"], kind, p)
            for line in e["lines"]:
                for p in line["points"]:
                    assert _inside(p["x"], p["y"]), (e["id"], p)
            if e["id"] == "robots":
                spheres.append(len(e["spheres"]))
    assert spheres and all(n == robots for n in spheres), spheres
    return counts
