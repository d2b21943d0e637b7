"""Fuzzing the recorder's decoders (hypothesis): the publish-time stamper, the Foxglove
views, the recorder node's hot path, and the readers of damaged files.

Nothing escapes but the documented errors: the stamper and the node never raise (a
payload they cannot read is still recorded), the views count what they cannot use, and
reading or recovering a damaged file raises :class:`diffmas.recorder.reader.BadRecording` only.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import ALL_TYPES
from diffmas.recorder.foxglove import FoxgloveViews
from diffmas.recorder.node import RecorderNode
from diffmas.recorder.reader import BadRecording, open_recording
from diffmas.recorder.recover import recover
from diffmas.recorder.stamps import T_MAX, Stamper
from tests.recorder.memrec_fixture import memrec  # noqa: F401 - the fixture
from tests.strategies import message_strategy

FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                         HealthCheck.function_scoped_fixture])
KEYS = Keys("fz")
any_message = st.one_of(*(message_strategy(cls) for cls in ALL_TYPES))
numbers = st.sampled_from([b"1e999", b"-1e999", b"NaN", b"inf", b"-0", b"1e308", b"9" * 400, b"1_0", b"0x10", b"",
                           b"-", b"1.5", b"3", b"1e-400", b'"3"', b"[1,2]", b"[]", b"[1e999]"])


@st.composite
def stamp_payloads(draw: st.DrawFn) -> bytes:
    """Payloads shaped like the stamper's fast paths, with odd numbers in them."""
    t, tick = draw(numbers), draw(numbers)
    shape = draw(st.sampled_from([b'{"t":%s,"x":1}', b'{"tick":%s,"t":%s,"x":1}', b'{"x":1,"tick":%s,"t":%s}',
                                  b'{"t":[%s]}', b'{"tick":%s}']))
    return shape.replace(b"%s", t, 1).replace(b"%s", tick, 1)


@FUZZ
@given(st.lists(st.one_of(st.binary(max_size=120), stamp_payloads(), any_message.map(codec.encode)), max_size=10))
def test_stamper_never_raises_and_stamps_are_finite(payloads):
    s = Stamper()
    for p in payloads:
        t = s.sim_time(p)
        assert math.isfinite(t) and 0.0 <= t < T_MAX
        assert 0 <= s.stamp(p) < 2**64  # an MCAP time


VIEW_KEYS = [KEYS.tick, KEYS.status, KEYS.cmd(0), KEYS.cmd(5), KEYS.agent_tick(1), KEYS.agent_tick(300),
             KEYS.state_v1(1)]  # protocol version 1 (old recordings): the views read it too


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(VIEW_KEYS), st.one_of(st.binary(max_size=200),
                                                                 any_message.map(codec.encode))), max_size=12))
def test_foxglove_views_never_raise(msgs):
    """Arbitrary payloads, and valid messages of any type and content, on every key a view reads."""
    views = FoxgloveViews(KEYS, {"plant": {"sources": [{"position": [0.5, 0.5]}]}})
    with np.errstate(all="ignore"):  # absurd but valid numbers overflow numpy's squares
        for i, (key, payload) in enumerate(msgs):
            for topic, data, _log_ns, _pub_ns in views.feed(key, payload, i):
                assert isinstance(topic, str) and isinstance(data, bytes)
                json.loads(data)


@settings(FUZZ, max_examples=40)
@given(st.lists(st.tuples(st.one_of(st.sampled_from([KEYS.tick, KEYS.status, KEYS.done, KEYS.diag("run"),
                                                     KEYS.cmd(2), "fz/other"]),
                                    st.text(min_size=1, max_size=30).map(lambda s: f"diffmas/fz/{s}")),
                          st.one_of(st.binary(max_size=200), any_message.map(codec.encode), stamp_payloads()),
                          st.one_of(st.none(), st.binary(max_size=20), st.binary(min_size=16, max_size=16),
                                    st.binary(min_size=24, max_size=24))),
                max_size=15))
def test_recorder_node_records_anything_and_finalises(tmp_path_factory, msgs):
    path = tmp_path_factory.mktemp("fz") / "fz.mcap"
    node = RecorderNode(None, KEYS, path, {"run_id": "fz"}, chunk_size=4096)
    for key, payload, att in msgs:
        node.on_message(key, payload, att)
        node.poll(0.0)
    node.close()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count >= len(msgs)  # every bus message, plus any views


@pytest.fixture(scope="module")
def recording(memrec):  # noqa: F811
    return memrec.path.read_bytes()


def test_a_damaged_footer_record_raises_bad_recording(tmp_path):
    """One flipped bit in the footer's opcode makes the mcap library's own record parsing
    fail with ``struct.error`` (found by the fuzz test below): still a BadRecording."""
    raw = bytearray((Path(__file__).parent / "data" / "lossy-2x2-62eb73b.mcap").read_bytes())
    raw[len(raw) - 37] ^= 1 << 3  # footer = opcode, 3 × 8-byte fields, 4-byte CRC; then the 8-byte magic
    src = tmp_path / "damaged.mcap"
    src.write_bytes(bytes(raw))
    with pytest.raises(BadRecording, match="damaged.mcap: unreadable MCAP file"):
        open_recording(src)


@FUZZ
@given(st.data())
def test_damaged_files_raise_only_bad_recording(tmp_path_factory, recording, data):
    """Truncated, bit-flipped and spliced copies of a real recording."""
    raw = bytearray(recording)
    op = data.draw(st.sampled_from(["cut", "flip", "splice", "junk"]))
    if op == "cut":
        raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
    elif op == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            raw[data.draw(st.integers(0, len(raw) - 1))] ^= 1 << data.draw(st.integers(0, 7))
    elif op == "splice":
        at = data.draw(st.integers(8, len(raw) - 1))
        raw[at:at] = data.draw(st.binary(min_size=1, max_size=64))
    else:
        raw = bytearray(b"\x89MCAP0\r\n" + data.draw(st.binary(max_size=300)))
    d = tmp_path_factory.mktemp("dmg")
    src = d / "in.mcap"
    src.write_bytes(bytes(raw))
    try:
        rec = open_recording(src)
        for _ch, _msg in rec.messages():
            pass
    except BadRecording:
        pass
    try:
        recover(src, d / "out.mcap")
    except BadRecording:
        pass
