"""The view's core (view.feed): the recorder's views, byte for byte; latest frame only; losses counted."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Tick, pack_readings
from diffmas.recorder.foxglove import TOPIC_FIELD, TOPIC_SCENE, VIEWS
from diffmas.recorder.reader import open_recording
from diffmas.view.address import AddressError, check_address, parse_address, served_address
from diffmas.view.feed import ViewFeed, merge_scenes
from tests.recorder.memrec_fixture import memrec  # noqa: F401


class ListSink:
    def __init__(self) -> None:
        self.out: list[tuple[str, bytes, int]] = []
        self.time = 0
        self.watching = (True, True)

    def log(self, topic: str, payload: bytes, sim_ns: int) -> None:
        self.out.append((topic, payload, sim_ns))

    def tell_time(self, sim_ns: int) -> None:
        self.time = max(self.time, sim_ns)

    def watched(self) -> tuple[bool, bool]:
        return self.watching


def test_live_views_are_the_recorded_views_byte_for_byte(memrec):  # noqa: F811
    rec = open_recording(memrec.path)
    sink = ListSink()
    feed = ViewFeed(rec.keys, sink, rec.run_meta["scenario"])
    recorded, bus = [], []
    for ch, msg in rec.messages():
        (bus if rec.is_bus(ch) else recorded).append((ch.topic, msg))
    for topic, msg in bus:  # one at a time, in arrival order: as the recorder's thread took them
        feed.feed([topic], [msg.data])
    views = [(t, p, ns) for t, p, ns in sink.out if t in VIEWS]
    assert len(views) == len(recorded) > 100
    for topic in VIEWS:  # each view's frames in order (a held view's frame ends its batch)
        assert [v for v in views if v[0] == topic] == [(t, m.data, m.publish_time) for t, m in recorded
                                                      if t == topic], topic
    raw = [(t, p, ns) for t, p, ns in sink.out if t not in VIEWS]  # every bus message, at its publish time
    assert raw == [(t, m.data, m.publish_time) for t, m in bus]
    assert sink.time == max(m.publish_time for _, m in bus)
    assert feed.summary()["dropped"] == {} and feed.views.errors == 0


def _tick(k: int, m: int = 3) -> bytes:
    return codec.encode(Tick(tick=k, t=0.2 * k, live=(0, 1), sensors=pack_readings(np.full(m * m, float(k)))))


def test_a_batch_draws_and_sends_the_latest_field_only_and_counts_the_rest():
    sink = ListSink()
    feed = ViewFeed(Keys("r"), sink)
    keys = Keys("r")
    feed.feed([keys.tick] * 3, [_tick(0), _tick(1), _tick(2)])
    fields = [json.loads(p) for t, p, _ in sink.out if t == TOPIC_FIELD]
    assert len(fields) == 1 and fields[0]["timestamp"] == {"sec": 0, "nsec": 400_000_000}
    assert feed.dropped[TOPIC_FIELD] == 2 and feed.built[TOPIC_FIELD] == 1  # two never drawn
    assert sum(1 for t, _, _ in sink.out if t == keys.tick) == 3  # raw messages: all of them


def test_merged_scenes_keep_each_entity_once_as_last_drawn_and_every_trail():
    a = {"deletions": [], "entities": [{"id": "robots", "n": 1}, {"id": "trail/0"}, {"id": "sources"}]}
    b = {"deletions": [], "entities": [{"id": "robots", "n": 2}, {"id": "trail/1"}]}
    merged = json.loads(merge_scenes([json.dumps(a).encode(), json.dumps(b).encode()]))
    assert merged["entities"] == [{"id": "robots", "n": 2}, {"id": "trail/0"}, {"id": "sources"}, {"id": "trail/1"}]


def test_lost_bus_messages_are_counted_from_sequence_numbers():
    keys = Keys("r")
    feed = ViewFeed(keys, ListSink())
    pub = 7
    atts = [struct.pack("<QQd", pub, seq, 0.2 * seq) for seq in (0, 1, 4)]
    feed.feed([keys.tick] * 3, [_tick(0), _tick(1), _tick(4)], atts)
    assert feed.summary()["lost"] == 2
    assert feed.stamper.latest == pytest.approx(0.8)  # the attachments' times


def test_garbage_on_a_view_key_is_counted_and_sent_raw():
    keys = Keys("r")
    sink = ListSink()
    feed = ViewFeed(keys, sink)
    feed.feed([keys.tick, keys.status, keys.scenario], [b"{not json", b'{"t": "x"}', b"[]"])
    assert feed.views.errors == 2 and feed.bad_scenario == 1
    assert [t for t, _, _ in sink.out] == [keys.tick, keys.status, keys.scenario]


def test_addresses():
    assert parse_address("8765") == parse_address("127.0.0.1:8765")
    assert parse_address("[::1]:9").host == "::1" and parse_address("[::1]:9").url == "ws://[::1]:9"
    for bad, why in (("", "not a number"), (":80", "empty host"), ("x:99999", "outside"), ("[::1]9", "[HOST]")):
        with pytest.raises(AddressError, match=why):
            parse_address(bad)
    free = check_address(parse_address("0"))
    assert free.port > 0
    with pytest.raises(AddressError, match="--foxglove-linger -1"):
        served_address("0", -1)


def test_nothing_is_drawn_or_sent_unless_watched():
    keys = Keys("r")
    sink = ListSink()
    sink.watching = (False, False)
    feed = ViewFeed(keys, sink)
    done = b'{"t":1.0,"ticks":5,"dropped":{},"rejected":0}'
    feed.feed([keys.tick, keys.done], [_tick(0), done])
    assert sink.out == [] and feed.views is None and feed.done and feed.received == 2
    sink.watching = (True, False)  # raw channels only: no drawing
    feed.feed([keys.tick], [_tick(1)])
    assert [t for t, _, _ in sink.out] == [keys.tick] and feed.views is None
    sink.watching = (True, True)
    feed.feed([keys.tick], [_tick(2)])
    assert feed.watch_starts == 1 and [t for t, _, _ in sink.out][-1] == TOPIC_FIELD


def test_a_batch_of_states_draws_one_scene_of_the_latest_state_with_the_whole_trail(memrec):  # noqa: F811
    rec = open_recording(memrec.path)
    bus = [(ch.topic, msg.data) for ch, msg in rec.messages() if rec.is_bus(ch)]
    recorded = [json.loads(m.data) for ch, m in rec.messages() if ch.topic == TOPIC_SCENE]
    sink = ListSink()
    feed = ViewFeed(rec.keys, sink, rec.run_meta["scenario"])
    feed.feed([t for t, _ in bus], [p for _, p in bus])  # the whole run in one batch
    scenes = [json.loads(p) for t, p, _ in sink.out if t == TOPIC_SCENE]
    assert len(scenes) == 1 and feed.dropped[TOPIC_SCENE] == len(recorded) - 1 > 3
    robots = [e for e in scenes[0]["entities"] if e["id"] == "robots"]
    assert robots == [e for e in recorded[-1]["entities"] if e["id"] == "robots"]  # the latest state
    trail = next(e for e in scenes[0]["entities"] if e["id"].startswith("trail/"))
    drawn = [e for s in recorded for e in s["entities"] if e["id"].startswith("trail/")]
    for i, line in enumerate(trail["lines"]):  # robot i's trail: every position the recording drew
        points = [(p["x"], p["y"]) for p in drawn[0]["lines"][i]["points"]]
        for seg in drawn[1:]:
            points += [(p["x"], p["y"]) for p in seg["lines"][i]["points"][1:]]  # each starts where the last ended
        assert [(p["x"], p["y"]) for p in line["points"]] == points


def test_whole_state_views_are_paced_by_wall_time_and_the_latest_is_drawn_at_last():
    keys = Keys("r")
    sink = ListSink()
    feed = ViewFeed(keys, sink, frame_s=0.25)

    def drawn() -> list[float]:
        return [json.loads(p)["timestamp"]["nsec"] / 1e9 + json.loads(p)["timestamp"]["sec"]
                for t, p, _ in sink.out if t == TOPIC_FIELD]

    feed.feed([keys.tick], [_tick(0)], now=10.0)
    feed.feed([keys.tick], [_tick(1)], now=10.1)  # too soon: held
    feed.flush(10.2)
    assert drawn() == [0.0]
    feed.feed([keys.tick], [_tick(2)], now=10.2)  # replaces the held one
    feed.flush(10.3)  # due: the latest state
    assert drawn() == [0.0, pytest.approx(0.4)] and feed.dropped[TOPIC_FIELD] == 1
    feed.feed([keys.tick], [_tick(3)], now=10.35)
    feed.flush(math.inf)  # the run is over: what is held is drawn
    assert drawn()[-1] == pytest.approx(0.6) and feed.views.held() == []
    assert sum(1 for t, _, _ in sink.out if t == keys.tick) == 4  # raw messages: every one, at once
