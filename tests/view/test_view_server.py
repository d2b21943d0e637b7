"""The view's server (the Foxglove SDK's) with a real WebSocket client, in one process."""

from __future__ import annotations

import json
import socket
import time
from typing import Any

from diffmas.bus.keys import Keys
from diffmas.recorder.reader import open_recording
from diffmas.view.address import check_address, parse_address
from diffmas.view.feed import ViewFeed
from diffmas.view.server import Connections, ViewServer
from harness.fgclient import FIELD, SCENE, FoxgloveClient, check_views, open_ws
from tests.recorder.memrec_fixture import memrec  # noqa: F401


def test_a_client_subscribes_and_decodes_while_garbage_is_ignored(memrec):  # noqa: F811
    rec = open_recording(memrec.path)
    server = ViewServer(check_address(parse_address("0")), rec.keys)
    try:
        client = FoxgloveClient(server.addr.url)
        junk = open_ws(server.addr.url, open_timeout=10)
        for frame in ("garbage", '{"op": "subscribe", "subscriptions": "no"}', b"\x00\x01\x02"):
            junk.send(frame)
        end = time.monotonic() + 10
        while not server.listener.clients and time.monotonic() < end:
            time.sleep(0.01)
        feed = ViewFeed(rec.keys, server, rec.run_meta["scenario"])
        for ch, msg in rec.messages():
            if rec.is_bus(ch):
                feed.feed([ch.topic], [msg.data])
                time.sleep(0.0002)  # a pace the client keeps up with: nothing dropped in its outbox
        for topic in (FIELD, SCENE):  # each view's own count: the last scene may follow the last field
            client.wait_for([topic], feed.built[topic], timeout=30)
        counts = check_views(client.got, rec.run_id, memrec.n_agents)
        assert counts[FIELD] == feed.built[FIELD] and counts[SCENE] == feed.built[SCENE]
        tick = next(ch for ch in client.got.channels.values() if ch["topic"] == rec.keys.tick)
        assert json.loads(tick["schema"])["title"] == "diffmas.Tick"
        assert server.summary()["clients"] == 1
        junk.close()
        client.close()
    finally:
        server.stop()


def test_a_looped_replay_streams_every_loop_and_resets_the_clients(memrec):  # noqa: F811
    from diffmas.recorder.replay import plan
    from diffmas.view.replay import stream

    rec = open_recording(memrec.path)
    items = plan(rec)
    addr = check_address(parse_address("0"))
    lines: list[str] = []
    client: list[FoxgloveClient] = []

    def say(line: str) -> None:
        lines.append(line)
        if "open ws://" in line:
            client.append(FoxgloveClient(addr.url, {FIELD}))

    sent = stream(rec, items, addr, rate=0.0, loops=2, wait=10.0, say=say)
    assert sent == 2 * len(items)
    c = client[0]
    try:
        ticks = sum(1 for it in items if it.key == rec.keys.tick)
        c.wait_for([FIELD], 1, timeout=10)
        assert len(set(c.got.sessions)) == 2, c.got.sessions  # the second loop: a new session
        assert c.count(FIELD) <= 2 * ticks
        assert any("diffmas replay: served" in line for line in lines), lines
    finally:
        c.close()


def _mute(url: str, topics: set[str]) -> tuple[socket.socket, Any]:
    """A client that subscribes to ``topics`` and then never reads (a tiny receive buffer:
    the server's writes to it stall at once); returns its socket and connection."""
    host, port = url[len("ws://"):].rsplit(":", 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.settimeout(10)
    s.connect((host, int(port)))
    ws = open_ws(url, sock=s, max_queue=1, open_timeout=10)
    ws.recv(timeout=10)  # serverInfo
    adv = json.loads(ws.recv(timeout=10))
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i + 1, "channelId": ch["id"]} for i, ch in enumerate(adv["channels"]) if ch["topic"] in topics]}))
    return s, ws


def test_a_client_that_never_reads_is_counted_slow_and_a_reader_is_not():
    keys = Keys("r")
    server = ViewServer(check_address(parse_address("0")), keys)
    try:
        reader = FoxgloveClient(server.addr.url, {FIELD})
        sock, mute = _mute(server.addr.url, {FIELD})
        end = time.monotonic() + 10
        while len(server.listener.clients) < 2 and time.monotonic() < end:
            time.sleep(0.01)
        frame = b'{"pad": "' + b"x" * 100_000 + b'"}'
        frames = 200
        for k in range(frames):  # 10 MB/s: a pace a reader keeps up with
            server.watched()
            server.check_clients(now=time.monotonic() + k)  # look at every frame
            server.log(FIELD, frame, k)
            time.sleep(0.01)
        mine, theirs = (f"{a[0]}:{a[1]}" for a in (sock.getsockname(), reader.ws.socket.getsockname()))
        slow = server.summary()["slow"]
        assert slow.get(mine, 0) > frames // 2, slow  # the mute client: stalled after a few megabytes
        assert slow.get(theirs, 0) < frames // 10, slow  # the reader kept up (a busy moment at most)
        reader.wait_for([FIELD], frames, timeout=30)
        assert mine in server.connections.queued() and Connections(server.addr.port, "/nonexistent").queued() == {}
        reader.close()
        sock.close()
    finally:
        server.stop()
