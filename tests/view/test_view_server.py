"""The view's server (the Foxglove SDK's) with a real WebSocket client, in one process."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recorder"))

from fgclient import FIELD, SCENE, FoxgloveClient, check_views, open_ws  # noqa: E402
from memrec_fixture import memrec  # noqa: E402,F401

from recorder.reader import open_recording  # noqa: E402
from view.address import check_address, parse_address  # noqa: E402
from view.feed import ViewFeed  # noqa: E402
from view.server import ViewServer  # noqa: E402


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
        client.wait_for([FIELD, SCENE], feed.built[FIELD], timeout=30)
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
    from recorder.replay import plan
    from view.replay import stream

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
