"""MCAP writing: a channel per key with its schema; chunks closed at 4 MiB or every flush_interval.

Messages go in batches through :class:`diffmas.recorder.chunks.BatchWriter`, which writes
the bytes the ``mcap`` library's ``Writer`` would (but zstd chunks at level 1, as the
C++ writer), without its Python per message.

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
from collections.abc import Sequence
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType

from diffmas.bus import codec
from diffmas.bus.messages import Message
from diffmas.recorder.chunks import BatchWriter, MessageBatch
from diffmas.recorder.messages import bus_schema

PROFILE = ""
LIBRARY = "diffmas"
CHUNK_SIZE = 4 << 20
"""Bytes after which a chunk closes.  Chunks also close every ``flush_interval``, which
bounds what a SIGKILL loses, so the size only matters under heavy traffic: there a
larger one spreads each chunk's fixed cost on the writer's thread (the compressor call,
the message indexes, the writes) over more messages: with 4 kB payloads 4 MiB chunks
cost less CPU per message than the mcap library's default of 1 MiB or the C++ writer's
768 KiB (``bench/bench_recorder.py``)."""
COMPRESSION = ("zstd", "lz4", "none")
"""Chunk compressions the recorder offers."""
CHANNEL_ORIGIN = "diffmas.origin"
"""Channel metadata key: ``bus`` for recorded bus traffic, ``derived`` for added views."""


_COMPRESSION_TYPE = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class McapLog:
    """An MCAP file being written (not thread-safe: the caller serialises).

    The hot path is :meth:`add_encoded`: a batch of Message records packed by
    :class:`diffmas.recorder.chunks.MessageBatch`.
    """

    def __init__(self, stream: IO[bytes], chunk_size: int = CHUNK_SIZE, compression: str = "zstd",
                 flush_interval: float = 0.1) -> None:
        if compression not in _COMPRESSION_TYPE:
            raise ValueError(f"compression {compression!r}: expected one of {', '.join(COMPRESSION)}")
        self.stream = stream
        self.mcap = BatchWriter(stream, chunk_size=chunk_size, compression=_COMPRESSION_TYPE[compression])
        self.mcap.start(profile=PROFILE, library=LIBRARY)
        self.flush_interval = flush_interval
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.messages = 0
        """Messages written so far (bus and derived)."""
        self.pending = False
        """Whether messages were added since the last flush."""
        self.opened = 0.0
        """Monotonic time (s) of the first of those."""
        self.closed = False
        self._sync()

    # --- schemas and channels ---------------------------------------------------
    def schema(self, name: str, data: bytes, encoding: str = codec.SCHEMA_ENCODING) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self.mcap.register_schema(name=name, encoding=encoding, data=data)
            self._schemas[name] = sid
        return sid

    def bus_schema(self, cls: type[Message] | None) -> int:
        return self.schema(*bus_schema(cls))

    def channel(self, topic: str, schema_id: int, origin: str = "bus", encoding: str = codec.ENCODING) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.mcap.register_channel(topic=topic, message_encoding=encoding, schema_id=schema_id,
                                                    metadata={CHANNEL_ORIGIN: origin})
            self._channels[topic] = cid
        return cid

    def has_channel(self, topic: str) -> bool:
        return topic in self._channels

    # --- messages -----------------------------------------------------------------
    def add_encoded(self, batch: MessageBatch) -> None:
        """Add packed messages (their sequence numbers already set)."""
        self.mcap.add_encoded(batch)
        self._wrote(len(batch))

    def write(self, channel_ids: Sequence[int], payloads: Sequence[bytes], log_times_ns: Sequence[int],
              publish_times_ns: Sequence[int]) -> None:
        """Messages numbered per channel from 0 in the order written (derived channels)."""
        seqs = []
        for cid in channel_ids:
            seq = self._seq.get(cid, 0)
            self._seq[cid] = seq + 1
            seqs.append(seq & 0xFFFFFFFF)
        if payloads:
            self.mcap.add_batch(np.asarray(channel_ids, np.uint16), np.asarray(log_times_ns, np.uint64), payloads,
                                np.asarray(publish_times_ns, np.uint64), np.asarray(seqs, np.uint32))
            self._wrote(len(payloads))

    def _wrote(self, n: int) -> None:
        if n:
            self.messages += n
            if not self.pending:
                self.pending = True
                self.opened = time.monotonic()

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self.mcap.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})
        self._sync()

    # --- durability ---------------------------------------------------------------
    def flush_due(self, now: float | None = None) -> bool:
        """Whether the open chunk is older than ``flush_interval``."""
        return self.pending and (now if now is not None else time.monotonic()) - self.opened >= self.flush_interval

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        if self.closed:
            return
        self._sync()

    def _sync(self) -> None:
        self.mcap.flush()
        self.pending = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.mcap.finish()
            self.stream.flush()
            try:
                os.fsync(self.stream.fileno())
            except (OSError, ValueError, AttributeError):
                pass
