"""A small, fast MCAP writer (format: the MCAP specification, records and summary).

Why not ``mcap.writer.Writer``: the recorder's hot path is one ``add_message`` per bus
message, and there the library's per-message objects cost ~5 µs; here a message is
one struct header and one append to the open chunk (~1 µs), so the recorder keeps
up with what a bare Zenoh subscriber receives.  Files are checked in the tests by the
``mcap`` Python reader and the TypeScript ``@mcap/core`` reader (CRCs validated).

Schema and channel records go straight into the data section, outside chunks, so a
file cut short by a crash never loses the definition of a channel whose messages
made it; messages go into chunks, each followed by its message index records.

With ``threaded=True`` a closed chunk is compressed, checksummed and written by a
writer thread (zstandard and zlib release the GIL, so this runs beside the thread
that receives messages); at most ``queue_chunks`` closed chunks wait for it, then
``add_message`` blocks: back-pressure, never loss.  Every write to the stream goes
through that one thread, in order.
"""

from __future__ import annotations

import queue
import struct
import threading
import time
import zlib
from typing import IO, Callable

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x07, 0x08, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log_time, publish_time
_MSG_FIXED = 2 + 4 + 8 + 8
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_pack_msg = _MSG.pack
_monotonic = time.monotonic


def _str(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _map_ss(m: dict[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in m.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


def _compressor(name: str) -> Callable[[bytes], bytes]:
    if name == "zstd":
        import zstandard

        c = zstandard.ZstdCompressor(level=1)
        return c.compress
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if name in ("", "none"):
        return bytes
    raise ValueError(f"unknown compression {name!r} (zstd, lz4 or none)")


class FastWriter:
    """Writes an indexed, chunked MCAP file to a binary stream (not thread-safe)."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 256 * 1024, compression: str = "zstd",
                 threaded: bool = False, queue_chunks: int = 4) -> None:
        self.stream = stream
        self.chunk_size = chunk_size
        self.compression = "" if compression == "none" else compression
        self._compress = _compressor(compression)
        self.pos = 0
        self._schemas: list[bytes] = []  # record bodies, for the summary
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time: int | None = None
        self.end_time = 0
        self._next_schema = 1
        self._next_channel = 0
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}
        self._c_start = 0
        self._c_end = 0
        self.opened = 0.0
        """When the open chunk got its first message (monotonic s)."""
        self.finished = False
        self._closed_messages = 0
        self._error: BaseException | None = None
        self._jobs: queue.Queue[Callable[[], None] | None] | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            self._jobs = queue.Queue(maxsize=queue_chunks)
            self._thread = threading.Thread(target=self._worker, name="mcap-writer", daemon=True)
            self._thread.start()

    # --- the writer thread ------------------------------------------------------
    def _worker(self) -> None:
        assert self._jobs is not None
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                if self._error is None:
                    job()
            except BaseException as exc:  # reported to the caller at the next submit/flush
                self._error = exc
            finally:
                self._jobs.task_done()

    def _submit(self, job: Callable[[], None]) -> None:
        if self._error is not None:
            raise self._error
        if self._jobs is None:
            job()
        else:
            self._jobs.put(job)

    def _drain(self) -> None:
        if self._jobs is not None:
            self._jobs.join()
        if self._error is not None:
            raise self._error

    @property
    def message_count_all(self) -> int:
        """Messages added so far, written or still in the open chunk."""
        return self._closed_messages + sum(len(v) for v in self._index.values()) // 2

    def _write(self, data: bytes) -> None:
        self.stream.write(data)
        self.pos += len(data)

    def start(self, profile: str = "", library: str = "diffmas") -> None:
        data = MAGIC + _record(OP_HEADER, _str(profile) + _str(library))
        self._submit(lambda: self._write(data))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._next_schema
        self._next_schema += 1
        body = _U16.pack(sid) + _str(name) + _str(encoding) + _U32.pack(len(data)) + data
        self._schemas.append(body)
        rec = _record(OP_SCHEMA, body)
        self._submit(lambda: self._write(rec))
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        cid = self._next_channel
        self._next_channel += 1
        body = _U16.pack(cid) + _U16.pack(schema_id) + _str(topic) + _str(message_encoding) + _map_ss(metadata or {})
        self._channels.append(body)
        self._counts[cid] = 0
        rec = _record(OP_CHANNEL, body)
        self._submit(lambda: self._write(rec))
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        chunk = self._chunk
        if not chunk:
            self.opened = _monotonic()
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = []
        idx += (log_time, len(chunk))
        chunk += _pack_msg(OP_MESSAGE, _MSG_FIXED + len(data), channel_id, sequence, log_time, publish_time)
        chunk += data
        if len(chunk) >= self.chunk_size:
            self.close_chunk()

    @property
    def pending(self) -> bool:
        """Whether a chunk is open (messages not yet written through)."""
        return bool(self._chunk)

    def close_chunk(self) -> None:
        """Hand the open chunk over to be compressed and written (no-op if empty)."""
        if not self._chunk:
            return
        raw, index = self._chunk, self._index
        self._chunk, self._index = bytearray(), {}
        self._closed_messages += sum(len(v) for v in index.values()) // 2
        self._submit(lambda: self._write_chunk(raw, index))

    def _write_chunk(self, raw: bytearray, index: dict[int, list[int]]) -> None:
        times = [t for entries in index.values() for t in entries[0::2]]
        c_start, c_end = min(times), max(times)
        data = self._compress(raw)
        body = (struct.pack("<QQQI", c_start, c_end, len(raw), zlib.crc32(raw)) + _str(self.compression)
                + _U64.pack(len(data)) + data)
        chunk_start = self.pos
        self._write(_record(OP_CHUNK, body))
        chunk_len = self.pos - chunk_start
        offsets = []
        index_start = self.pos
        for cid, entries in index.items():
            offsets.append((cid, self.pos))
            pairs = struct.pack(f"<{len(entries)}Q", *entries)
            self._write(_record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(pairs)) + pairs))
            self.message_count += len(entries) // 2
            self._counts[cid] += len(entries) // 2
        index_len = self.pos - index_start
        omap = b"".join(struct.pack("<HQ", cid, off) for cid, off in offsets)
        self._chunk_indexes.append(
            struct.pack("<QQQQ", c_start, c_end, chunk_start, chunk_len) + _U32.pack(len(omap)) + omap
            + _U64.pack(index_len) + _str(self.compression) + struct.pack("<QQ", len(data), len(raw)))
        if self.start_time is None or c_start < self.start_time:
            self.start_time = c_start
        self.end_time = max(self.end_time, c_end)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _record(OP_METADATA, _str(name) + _map_ss(data))

        def job() -> None:
            start = self.pos
            self._write(rec)
            self._metadata_indexes.append(struct.pack("<QQ", start, self.pos - start) + _str(name))

        self._submit(job)

    def flush(self, wait: bool = True) -> None:
        """Write the open chunk and everything queued through to the OS (``wait``: before returning)."""
        self.close_chunk()
        self._submit(self.stream.flush)
        if wait:
            self._drain()

    def finish(self) -> None:
        if self.finished:
            return
        self.finished = True
        self.close_chunk()
        self._drain()
        if self._jobs is not None:
            self._jobs.put(None)
            assert self._thread is not None
            self._thread.join()
            self._jobs = None
        self._write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self.pos
        crc = 0
        groups = []

        def group(op: int, bodies: list[bytes]) -> None:
            nonlocal crc
            if not bodies:
                return
            start = self.pos
            for body in bodies:
                rec = _record(op, body)
                crc = zlib.crc32(rec, crc)
                self._write(rec)
            groups.append((op, start, self.pos - start))

        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in self._counts.items())
        stats = (struct.pack("<QHIIII", self.message_count, len(self._schemas), len(self._channels), 0,
                             len(self._metadata_indexes), len(self._chunk_indexes))
                 + struct.pack("<QQ", self.start_time or 0, self.end_time) + _U32.pack(len(counts)) + counts)
        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        group(OP_STATISTICS, [stats])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        offsets_start = self.pos
        group(OP_SUMMARY_OFFSET, [struct.pack("<BQQ", op, start, length) for op, start, length in list(groups)])
        footer_head = _REC.pack(OP_FOOTER, 8 + 8 + 4) + struct.pack("<QQ", summary_start, offsets_start)
        crc = zlib.crc32(footer_head, crc)
        self._write(footer_head + _U32.pack(crc))
        self._write(MAGIC)
        self.stream.flush()
