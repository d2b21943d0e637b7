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
