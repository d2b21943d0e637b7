"""The recorder's batch paths against their one-at-a-time references.

- :class:`diffmas.recorder.chunks.BatchWriter` writes, byte for byte, the file
  ``mcap.writer.Writer`` writes for the same calls (any batch splits, flushes,
  metadata, schemas and channels registered mid-chunk, payloads of 0 bytes and larger
  than ``chunk_size``), for each compression (zstd at the library's level); at the
  default zstd level the files differ only inside the chunks' compressed data.
- :meth:`diffmas.recorder.stamps.Stamper.stamp_batch` gives what :meth:`Stamper.stamp` gives
  payload by payload, and leaves the same ticks and latest time.
- :meth:`diffmas.recorder.node.RecorderNode.record` counts sequence numbers exactly as
  :class:`diffmas.recorder.gaps.SeqTracker` does message by message, and records the same
  MCAP sequence numbers.
"""

from __future__ import annotations

import io
import json
import struct
from typing import Any

import numpy as np
import pytest
import zstandard
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from diffmas.bus import codec
from diffmas.bus.attachment import ATTACHMENT_FIELDS, TIMED_FIELDS
from diffmas.bus.keys import Keys
from diffmas.bus.messages import ALL_TYPES
from diffmas.recorder.chunks import LIBRARY_ZSTD_LEVEL, ZSTD_LEVEL, BatchWriter, MessageBatch
from diffmas.recorder.gaps import SeqTracker
from diffmas.recorder.node import RecorderNode
from diffmas.recorder.stamps import T_MAX, Stamper, payload_window
from tests.strategies import message_strategy

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                            HealthCheck.function_scoped_fixture])
COMPRESSIONS = [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD]
U64 = st.integers(0, 2**64 - 1)


# --- byte-identical files ------------------------------------------------------------
@st.composite
def writer_calls(draw: st.DrawFn) -> tuple[int, list[tuple[Any, ...]]]:
    """A chunk size and a sequence of writer calls; message runs come with the points
    where the batch writer splits them into batches."""
    chunk_size = draw(st.sampled_from([0, 1, 100, 700, 4096, 1 << 20]))
    calls: list[tuple[Any, ...]] = []
    schemas = channels = 0
    for _ in range(draw(st.integers(0, 14))):
        kind = draw(st.sampled_from(["schema", "channel", "messages", "messages", "messages", "metadata", "flush"]))
        if kind == "schema" or (kind == "channel" and schemas == 0):
            calls.append(("schema", draw(st.text(max_size=8)), draw(st.binary(max_size=60))))
            schemas += 1
        elif kind == "channel" or (kind == "messages" and channels == 0):
            calls.append(("channel", draw(st.text(max_size=12)), draw(st.integers(0, schemas)),
                          draw(st.dictionaries(st.text(max_size=4), st.text(max_size=4), max_size=2))))
            channels += 1
        elif kind == "messages":
            size = st.one_of(st.integers(0, 40), st.sampled_from([0, chunk_size, chunk_size + 1, 5000]))
            data = size.map(lambda n: bytes(range(256)) * (n // 256) + bytes(n % 256))
            msgs = draw(st.lists(st.tuples(st.integers(1, channels), U64, data, U64, st.integers(0, 2**32 - 1)),
                                 min_size=1, max_size=30))
            cuts = sorted(draw(st.lists(st.integers(0, len(msgs)), max_size=4)))
            calls.append(("messages", msgs, cuts))
        elif kind == "metadata":
            calls.append(("metadata", draw(st.text(max_size=6)),
                          draw(st.dictionaries(st.text(max_size=4), st.text(max_size=8), max_size=3))))
        else:
            calls.append(("flush",))
    return chunk_size, calls


def _write_both(chunk_size: int, calls: list[tuple[Any, ...]], compression: CompressionType,
                zstd_level: int | None = LIBRARY_ZSTD_LEVEL) -> tuple[bytes, bytes]:
    """The library's file and ours for the same calls; ours at ``zstd_level`` (None: our default)."""
    lib_out, batch_out = io.BytesIO(), io.BytesIO()
    lib = Writer(lib_out, chunk_size=chunk_size, compression=compression)
    level = {} if zstd_level is None else {"zstd_level": zstd_level}
    ours = BatchWriter(batch_out, chunk_size=chunk_size, compression=compression, **level)
    lib.start("prof", "lib")
    ours.start("prof", "lib")
    for call in calls:
        if call[0] == "schema":
            assert lib.register_schema(call[1], "jsonschema", call[2]) == ours.register_schema(call[1], "jsonschema",
                                                                                                call[2])
        elif call[0] == "channel":
            assert (lib.register_channel(call[1], "json", call[2], call[3])
                    == ours.register_channel(call[1], "json", call[2], call[3]))
        elif call[0] == "metadata":
            lib.add_metadata(call[1], call[2])
            ours.add_metadata(call[1], call[2])
        elif call[0] == "flush":
            lib.flush()
            ours.flush()
        else:
            msgs, cuts = call[1], call[2]
            for cid, log, data, pub, seq in msgs:
                lib.add_message(cid, log, data, pub, seq)
            for a, b in zip([0, *cuts], [*cuts, len(msgs)]):
                part = msgs[a:b]
                if part:
                    cid, log, data, pub, seq = zip(*part)
                    ours.add_batch(np.array(cid, np.uint16), np.array(log, np.uint64), list(data),
                                   np.array(pub, np.uint64), np.array(seq, np.uint32))
    lib.finish()
    ours.finish()
    return lib_out.getvalue(), batch_out.getvalue()


@pytest.mark.parametrize("compression", COMPRESSIONS, ids=lambda c: c.name.lower())
@SETTINGS
@given(writer_calls())
@example((0, []))  # no messages at all
@example((100, [("schema", "s", b"{}"), ("channel", "a", 1, {}), ("channel", "b", 1, {})]))  # never in a chunk
@example((100, [("schema", "s", b"{}"), ("channel", "a", 1, {}), ("messages", [(1, 5, bytes(300), 7, 0)], []),
                ("messages", [(1, 3, b"", 1, 1), (1, 9, b"x", 2, 2)], [1])]))  # one message past chunk_size
@example((100, [("schema", "s", b"{}"), ("channel", "a", 1, {}),  # a chunk of exactly chunk_size: stays open
                ("messages", [(1, 1, bytes(200), 1, 0), (1, 2, bytes(19), 2, 1), (1, 3, bytes(19), 3, 2),
                              (1, 4, b"", 4, 3)], [])]))
def test_batch_writer_writes_the_libraries_bytes(compression, case):
    lib, ours = _write_both(*case, compression)
    assert ours == lib


def _chunks(raw: bytes) -> list[Chunk]:
    return [r for r in StreamReader(io.BytesIO(raw), emit_chunks=True).records if isinstance(r, Chunk)]


def test_default_zstd_level_is_the_cpp_writers_and_changes_only_the_compressed_bytes():
    """By default chunks are zstd level 1 (the C++ MCAP writer's default), not the Python
    library's 3: the same records inside, each chunk the level-1 frame of them."""
    calls = [("schema", "s", b'{"type":"object"}'), ("channel", "a", 1, {}), ("channel", "b", 1, {}),
             ("messages", [(1 + i % 2, 10 + i, b'{"t":%.3f,"x":[%d,%d]}' % (i / 7, i * i, i % 13), 100 + i, i)
                           for i in range(4000)], [1000, 2500])]
    lib, ours = _write_both(8192, calls, CompressionType.ZSTD, zstd_level=None)  # BatchWriter's default, as McapLog's
    assert ZSTD_LEVEL == 1
    ours_chunks, lib_chunks = _chunks(ours), _chunks(lib)
    assert len(ours_chunks) == len(lib_chunks) > 5
    for mine, theirs in zip(ours_chunks, lib_chunks):
        raw = zstandard.decompress(mine.data, max_output_size=mine.uncompressed_size)
        assert raw == zstandard.decompress(theirs.data, max_output_size=theirs.uncompressed_size)
        assert mine.uncompressed_crc == theirs.uncompressed_crc
        assert mine.data == zstandard.ZstdCompressor(level=1).compress(raw)
    assert any(m.data != t.data for m, t in zip(ours_chunks, lib_chunks))  # the levels do differ on these
    assert [(c.id, m.log_time, m.data) for _, c, m in make_reader(io.BytesIO(ours)).iter_messages()] == \
        [(c.id, m.log_time, m.data) for _, c, m in make_reader(io.BytesIO(lib)).iter_messages()]


def test_batch_writer_file_reads_back():
    calls = [("schema", "s", b"{}"), ("channel", "a", 1, {"k": "v"}), ("channel", "b", 1, {}),
             ("messages", [(1 + i % 2, 10 + i, b"%d" % i, 100 + i, i) for i in range(500)], [7, 300]),
             ("metadata", "m", {"x": "1"}), ("flush",), ("messages", [(2, 1, b"", 0, 9)], [])]
    lib, ours = _write_both(700, calls, CompressionType.ZSTD)
    assert ours == lib
    reader = make_reader(io.BytesIO(ours))
    summary = reader.get_summary()
    assert summary.statistics.message_count == 501 and summary.statistics.channel_message_counts == {1: 250, 2: 251}
    assert [m.data for _, _, m in reader.iter_messages(log_time_order=False)][:3] == [b"0", b"1", b"2"]
    assert len(summary.chunk_indexes) == summary.statistics.chunk_count > 2


# --- stamps --------------------------------------------------------------------------------
NUMBERS = st.one_of(
    st.integers(0, 10**19).map(lambda n: b"%d" % n),
    st.floats(0, 2e10, allow_nan=False).map(lambda t: repr(t).encode()),
    st.floats(0, 1e5, allow_nan=False).map(lambda t: b"%.6f" % t),
    st.sampled_from([b"1.", b"1e5", b"-1", b"00012.5000", b"9" * 17, b"9" * 16 + b".5", b"1.2.3", b"", b"[1,2]",
                     b"9007199254740993", b"0.9007199254740993", b"1" * 19, b"17999999999.9", b"18000000000",
                     b".5", b"1e999", b"NaN"]))


@st.composite
def timed_payloads(draw: st.DrawFn) -> bytes:
    shape = draw(st.sampled_from([b'{"t":%s,"x":1}', b'{"tick":%s,"t":%s,"x":1}', b'{"tick":%s}', b'{"t":%s}',
                                  b'{"t":[%s]}', b'{"tick":%s,"t":%s}', b'{"t":%s', b'{"tick":%s,"t"']))
    return shape.replace(b"%s", draw(NUMBERS), 1).replace(b"%s", draw(NUMBERS), 1)


any_payload = st.one_of(timed_payloads(), st.binary(max_size=40),
                        st.one_of(*(message_strategy(cls) for cls in ALL_TYPES)).map(codec.encode))


@SETTINGS
@given(st.lists(any_payload, min_size=1, max_size=25), st.lists(any_payload, max_size=5))
def test_stamp_batch_is_stamp_in_turn(payloads, before):
    one, many, packed, headed = Stamper(), Stamper(), Stamper(), Stamper()
    for p in before:  # some state already: ticks known, a latest time
        for s in (one, many, packed, headed):
            s.stamp(p)
    want = [one.stamp(p) for p in payloads]
    assert many.stamp_batch(payload_window(payloads), payloads).tolist() == want
    batch = MessageBatch(payloads)  # reading the packed records: zeros in the headers' places...
    assert packed.stamp_batch(batch.window, payloads).tolist() == want
    n = len(payloads)
    batch.set_headers(np.full(n, 0x3131, np.uint16), np.full(n, 0x3030303030303030, np.uint64),
                      np.full(n, 2**64 - 1, np.uint64), np.full(n, 0x2C2C2C2C, np.uint32))
    assert headed.stamp_batch(batch.window, payloads).tolist() == want  # ... then headers (digits, commas)
    for s in (many, packed, headed):
        assert (s.latest, s.ticks) == (one.latest, one.ticks)


def test_stamp_batch_is_exact_on_every_kind_of_float():
    """Times of 15 to 17 significant digits, where a mantissa past 2^53 must go the slow way."""
    rng = np.random.default_rng(7)
    values = np.concatenate([rng.uniform(0, 1, 3000), rng.uniform(0, 2e10, 3000), rng.exponential(5.0, 3000)])
    payloads = [b'{"t":%s,"x":0}' % repr(float(v)).encode() for v in values]
    payloads += [b'{"t":%s}' % (b"%.*f" % (int(k), float(v))) for k, v in zip(rng.integers(0, 18, 3000), values)]
    one, many = Stamper(), Stamper()
    assert many.stamp_batch(payload_window(payloads), payloads).tolist() == [one.stamp(p) for p in payloads]


def test_stamp_batch_reads_the_usual_shapes_itself(monkeypatch):
    times = [b"%.6f" % (i / 7) for i in range(50)] + [b"%.3f" % (i * 0.1) for i in range(50)]
    payloads = [b'{"t":%s,"n":1}' % t for t in times[:50]] + [b'{"tick":%d,"t":%s,"a":0}' % (i, t)
                                                              for i, t in enumerate(times[50:])]
    calls: list[bytes] = []
    s = Stamper()
    monkeypatch.setattr(s, "stamp", lambda p: calls.append(p) or 0)  # the one-by-one path
    got = s.stamp_batch(payload_window(payloads), payloads)
    assert calls == [] and got.tolist() == [round(float(t) * 1e9) for t in times]
    assert s.ticks == {i: float(t) for i, t in enumerate(times[50:])} and s.latest == float(times[49])


GIVEN = st.one_of(st.floats(0, 2e10), st.just(float("nan")),
                  st.sampled_from([-0.0, -1.0, float("inf"), T_MAX, 1e300, 5e-324]))


def _stamp_with_given(s: Stamper, payloads: list[bytes], given: list[float]) -> list[int]:
    """The reference for given times, message by message: a valid one is the time (it moves
    the latest time, teaches no tick); otherwise (NaN: none) the payload's, as :meth:`Stamper.stamp`."""
    out = []
    for p, g in zip(payloads, given):
        if 0.0 <= g < T_MAX:
            s.latest = max(s.latest, g)
            out.append(round(g * 1e9))
        else:
            out.append(s.stamp(p))
    return out


@SETTINGS
@given(st.lists(st.tuples(any_payload, GIVEN), min_size=1, max_size=25), st.lists(any_payload, max_size=5),
       st.booleans())
def test_stamp_batch_takes_given_times_and_reads_only_the_other_payloads(rows, before, all_given):
    payloads = [p for p, _ in rows]
    given = [g if not all_given else (g if 0 <= g < T_MAX else 1.5) for _, g in rows]
    one, many = Stamper(), Stamper()
    for p in before:
        one.stamp(p), many.stamp(p)
    want = _stamp_with_given(one, payloads, given)
    batch = MessageBatch(payloads)
    assert many.stamp_batch(batch.window, payloads, np.array(given)).tolist() == want
    assert (many.latest, many.ticks) == (one.latest, one.ticks)


def test_stamp_batch_reads_no_payload_when_every_time_is_given():
    payloads = [b"not even JSON", b'{"t":9.0}', b'{"tick":3,"t":1.0}']

    def window(rows: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
        raise AssertionError("a payload was read")

    s = Stamper()
    assert s.stamp_batch(window, payloads, np.array([0.25, 2.0, 0.5])).tolist() == [250_000_000, 2_000_000_000,
                                                                                    500_000_000]
    assert (s.latest, s.ticks) == (2.0, {})


# --- sequence numbers --------------------------------------------------------------------
class NoBus:
    def subscribe(self, keyexpr: str, handler: Any) -> None:
        pass


ATT = struct.Struct("<QQ")
TIMED = struct.Struct("<QQd")
_pub_seq = st.tuples(st.integers(0, 2), st.one_of(st.integers(0, 12), st.sampled_from([2**64 - 1, 2**32, 2**32 + 1])))
attachments = st.one_of(
    _pub_seq.map(lambda ps: ATT.pack(*ps)),
    st.tuples(_pub_seq, GIVEN).map(lambda pg: TIMED.pack(*pg[0], pg[1])),
    st.none(), st.binary(max_size=26))


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(["k/a", "k/b", "k/c"]), attachments), max_size=60),
       st.lists(st.integers(0, 60), max_size=5))
@example([("k/a", ATT.pack(1, 2**64 - 1)), ("k/a", ATT.pack(1, 0))], [])  # no wrap-around
def test_record_counts_sequences_as_the_tracker_does(tmp_path_factory, msgs, cuts):
    path = tmp_path_factory.mktemp("seq") / "s.mcap"
    node = RecorderNode(NoBus(), Keys("s"), path, views=False, chunk_size=512)
    batch = [(f"diffmas/s/{key}", b'{"t":%d}' % i, att, 1000 + i) for i, (key, att) in enumerate(msgs)]
    cuts = sorted(c for c in cuts if c <= len(batch))
    for a, b in zip([0, *cuts], [*cuts, len(batch)]):
        node.record(batch[a:b])
    tracker = SeqTracker()
    unnumbered: dict[str, int] = {}
    want_seq = []
    for key, _, att, _ in batch:
        if att is not None and len(att) in (16, 24):
            pub, seq = ATT.unpack_from(att)
            tracker.number(key, pub, seq)
            want_seq.append(seq & 0xFFFFFFFF)
        else:
            tracker.unnumbered += 1
            want_seq.append(unnumbered.get(key, 0))
            unnumbered[key] = want_seq[-1] + 1
    # Publish times: a 24-byte attachment's time where it is one, the payload's elsewhere.
    given = [struct.unpack("<d", att[16:])[0] if att is not None and len(att) == 24 else float("nan")
             for _, _, att, _ in batch]
    want_pub = _stamp_with_given(Stamper(), [p for _, p, _, _ in batch], given)
    refused = sum(1 for _, _, att, _ in batch if att is not None and len(att) == 24
                  and not 0.0 <= struct.unpack("<d", att[16:])[0] < T_MAX)
    got = node.seqs.summary()
    assert node.refused_times == refused
    node.close()
    assert got == tracker.summary()
    with open(path, "rb") as f:
        recorded = [(c.topic, m.sequence, m.log_time, m.publish_time)
                    for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert recorded == [(key, seq, t, pt) for (key, _, _, t), seq, pt in zip(batch, want_seq, want_pub)]


def test_record_stamps_timed_attachments_with_their_time_and_counts_a_bad_one(tmp_path):
    """A timed attachment's time is the message's publish_time (here on purpose not the
    payload's); a NaN or negative one is counted and the payload's time used instead."""
    path = tmp_path / "t.mcap"
    node = RecorderNode(NoBus(), Keys("s"), path, views=False)
    times = [0.5, float("nan"), 7.25, -3.0]
    batch = [("diffmas/s/k/a", b'{"t":%d.0}' % (i + 1), TIMED.pack(1, i, g), 1000 + i) for i, g in enumerate(times)]
    node.record(batch[:1] + batch[2:3])  # all timed: no payload read
    node.record(batch[1:2] + batch[3:])  # both refused
    node.record(batch[2:4])  # a valid time and a refused one
    node.close()
    with open(path, "rb") as f:
        reader = make_reader(f)
        got = [m.publish_time for _, _, m in reader.iter_messages(log_time_order=False)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["diffmas.recorder"]
    assert got == [500_000_000, 7_250_000_000, 2_000_000_000, 4_000_000_000, 7_250_000_000, 4_000_000_000]
    assert json.loads(meta["refused_times"]) == 3


def test_the_attachment_structs_read_as_their_numpy_layouts():
    """What the bus packs one by one (struct) the recorder reads in batches (numpy): the
    struct formats are derived from the record layouts; check they agree byte for byte."""
    from diffmas.bus.attachment import ATTACHMENT, ATTACHMENT_SIZES, TIMED

    raw = ATTACHMENT.pack(0x0123456789ABCDEF, 2**64 - 2)
    assert ATTACHMENT.format == "<QQ" and TIMED.format == "<QQd"
    got = np.frombuffer(raw, ATTACHMENT_FIELDS)[0]
    assert (int(got["pub"]), int(got["seq"])) == ATTACHMENT.unpack(raw)
    timed = TIMED.pack(0x0123456789ABCDEF, 2**64 - 2, 12.625)
    row = np.frombuffer(timed, TIMED_FIELDS)[0]
    assert (int(row["pub"]), int(row["seq"]), float(row["t"])) == TIMED.unpack(timed)
    assert ATTACHMENT_SIZES == (ATTACHMENT_FIELDS.itemsize, TIMED_FIELDS.itemsize) == (16, 24)


# --- the inbox, as the recorder's writer thread takes it -----------------------------
def test_inbox_columns_keep_order_times_and_missing_attachments(tmp_path):
    """Over a real (isolated) Zenoh session: a foreign put without an attachment is taken
    as None beside the bus's own numbered ones, and recorded unnumbered."""
    import time

    import zenoh

    from diffmas.bus.zconfig import zenoh_config
    from diffmas.bus.zenoh_bus import ZenohBus

    bus = ZenohBus(zenoh.open(zenoh_config("peer")))  # neither listens nor connects
    try:
        inbox = bus.subscribe_inbox("diffmas/s/**", capacity=64)
        bus.publish("diffmas/s/a", b'{"t":1.5}')
        bus.session.put("diffmas/s/b", b'{"t":2.5}')  # no attachment
        bus.publish("diffmas/s/a", b'{"t":3.5}')
        got: list[list[Any]] = [[], [], [], []]
        end = time.monotonic() + 5
        while len(got[0]) < 3 and time.monotonic() < end:
            for column, part in zip(got, inbox.take_columns(8)):
                column.extend(part)
            time.sleep(0.005)
        keys, payloads, atts, times = got
        assert keys == ["diffmas/s/a", "diffmas/s/b", "diffmas/s/a"] and payloads[1] == b'{"t":2.5}'
        assert [None if a is None else ATT.unpack(a) for a in atts] == [(bus.pub_id, 0), None, (bus.pub_id, 1)]
        assert times == sorted(times) and times[0] > 0
        node = RecorderNode(NoBus(), Keys("s"), tmp_path / "i.mcap", views=False)
        node.record_columns(keys, payloads, atts, times)
        summary = node.seqs.summary()
        node.close()
        assert summary["unnumbered"] == 1 and summary["gaps"] == 0 and summary["publishers"][0]["received"] == 2
    finally:
        bus.close()


def test_a_failing_writer_thread_ends_the_recorder_instead_of_blocking_the_run(tmp_path, monkeypatch):
    """Over a real (isolated) Zenoh session: if writing a batch fails on the writer thread,
    the node's thread raises it at its next poll (a stopped writer would let Zenoh's queue
    fill and block every publisher), and close still finalises the file, saying why."""
    import json
    import time

    import zenoh

    from diffmas.bus.zconfig import zenoh_config
    from diffmas.bus.zenoh_bus import ZenohBus

    bus = ZenohBus(zenoh.open(zenoh_config("peer")))  # neither listens nor connects
    path = tmp_path / "w.mcap"
    try:
        node = RecorderNode(None, Keys("w"), path, views=False)

        def broken(*columns: Any) -> None:
            raise OSError("disk full")

        monkeypatch.setattr(node, "record_columns", broken)
        node.attach(bus)
        bus.publish("diffmas/w/load/0", b'{"t":1.5}')
        end, failure = time.monotonic() + 10, None
        while failure is None and time.monotonic() < end:
            try:
                node.poll()
            except RuntimeError as exc:
                failure = exc
            time.sleep(0.01)
        assert failure is not None and "disk full" in str(failure)
        node.close()
        with open(path, "rb") as f:
            meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        assert "disk full" in json.loads(json.dumps(meta["diffmas.recorder"]))["writer_error"]
    finally:
        bus.close()
