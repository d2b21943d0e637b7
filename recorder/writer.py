"""MCAP writing: one channel per key, each with its schema; small, frequent chunks.

log_time is the receive time (wall clock, ns); publish_time is the simulated time
(ns).  A chunk is closed and written through to the OS when it reaches
``chunk_size`` bytes or when :meth:`McapLog.flush_due` finds it older than
``flush_interval`` seconds, so a recorder killed with SIGKILL loses at most the
traffic of the last fraction of a second (``diffmas recover`` reads the rest).
"""

from __future__ import annotations

import json
import os
import time
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from bus import codec
from bus.messages import Message

PROFILE = ""
LIBRARY = "diffmas"
COMPRESSION = ("zstd", "lz4", "none")
"""Chunk compressions the recorder offers."""
CHANNEL_ORIGIN = "diffmas.origin"
"""Channel metadata key: ``bus`` for recorded bus traffic, ``derived`` for added views."""


_COMPRESSION_TYPE = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class _Writer:
    """The ``mcap`` library's writer plus what the recorder needs to know of it:
    whether a chunk is open and since when, and how many messages it holds in all."""

    def __init__(self, stream: IO[bytes], chunk_size: int, compression: str) -> None:
        self.mcap = Writer(stream, chunk_size=chunk_size, compression=_COMPRESSION_TYPE[compression])
        self.pending = False
        self.opened = 0.0
        self.message_count_all = 0

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        if not self.pending:
            self.pending = True
            self.opened = time.monotonic()
        self.mcap.add_message(channel_id=channel_id, log_time=log_time, data=data,
                              publish_time=publish_time, sequence=sequence)
        self.message_count_all += 1

    def flush(self) -> None:
        self.mcap.flush()
        self.pending = False


class McapLog:
    """An MCAP file being written (not thread-safe: the caller serialises)."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 256 * 1024, compression: str = "zstd",
                 flush_interval: float = 0.1) -> None:
        if compression not in _COMPRESSION_TYPE:
            raise ValueError(f"compression {compression!r}: expected one of {', '.join(COMPRESSION)}")
        self.stream = stream
        self.writer = _Writer(stream, chunk_size, compression)
        self.writer.mcap.start(profile=PROFILE, library=LIBRARY)
        self.flush_interval = flush_interval
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.count = 0
        self.closed = False
        self._sync()

    # --- schemas and channels ---------------------------------------------------
    def schema(self, name: str, data: bytes, encoding: str = codec.SCHEMA_ENCODING) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self.writer.mcap.register_schema(name=name, encoding=encoding, data=data)
            self._schemas[name] = sid
        return sid

    def bus_schema(self, cls: type[Message] | None) -> int:
        if cls is None:
            # Traffic of a type this version does not know: still recorded, as JSON.
            return self.schema("diffmas.Unknown", b'{"title": "diffmas.Unknown", "type": "object"}')
        return self.schema(f"diffmas.{cls.__name__}", codec.json_schema_bytes(cls))

    def channel(self, topic: str, schema_id: int, origin: str = "bus", encoding: str = codec.ENCODING) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.writer.mcap.register_channel(topic=topic, message_encoding=encoding, schema_id=schema_id,
                                                    metadata={CHANNEL_ORIGIN: origin})
            self._channels[topic] = cid
        return cid

    def has_channel(self, topic: str) -> bool:
        return topic in self._channels

    # --- messages -----------------------------------------------------------------
    def write(self, channel_id: int, payload: bytes, log_time_ns: int, publish_time_ns: int,
              sequence: int | None = None) -> None:
        if sequence is None:
            sequence = self._seq.get(channel_id, 0)  # type: ignore[call-overload]
            self._seq[channel_id] = sequence + 1  # type: ignore[index]
        self.writer.add_message(channel_id, log_time_ns, payload, publish_time_ns, sequence & 0xFFFFFFFF)
        self.count += 1

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self.writer.mcap.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})
        self._sync()

    # --- durability ---------------------------------------------------------------
    def flush_due(self, now: float | None = None) -> bool:
        """Whether the open chunk is older than ``flush_interval``."""
        w = self.writer
        return w.pending and (now if now is not None else time.monotonic()) - w.opened >= self.flush_interval

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        if self.closed:
            return
        self.writer.flush()

    def _sync(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.mcap.finish()
            self.stream.flush()
            try:
                os.fsync(self.stream.fileno())
            except (OSError, ValueError, AttributeError):
                pass
