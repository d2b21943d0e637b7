"""MCAP writing: one channel per key, each with its message type's JSON Schema.

log_time is the receive time (wall clock, ns); publish_time is the simulated time
of the message (ns) where it has one.  Small chunks bound what a SIGKILL can lose.
"""

from __future__ import annotations

import json
from typing import IO, Any

import msgspec
from mcap.writer import CompressionType, Writer

from bus import codec
from bus.messages import Message

PROFILE = ""


class _Stamp(msgspec.Struct):
    """The fields a recorder reads from any message (others are skipped, fast)."""

    t: float | None = None


_stamp = msgspec.json.Decoder(_Stamp)


def sim_time_ns(payload: bytes) -> int | None:
    """The simulated time of a JSON message object in ns, or None if it has none."""
    try:
        t = _stamp.decode(payload).t
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    if isinstance(t, float) and t >= 0.0:
        return int(round(t * 1e9))
    return None


class McapLog:
    """An MCAP file being written."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 64 * 1024) -> None:
        self.stream = stream
        self.writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile=PROFILE, library="diffmas")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.count = 0
        self.closed = False

    def schema_id(self, cls: type[Message] | None) -> int:
        name = f"diffmas.{cls.__name__}" if cls else "diffmas.Unknown"
        sid = self._schemas.get(name)
        if sid is None:
            data = codec.json_schema_bytes(cls) if cls else b'{"title": "diffmas.Unknown"}'
            sid = self.writer.register_schema(name=name, encoding=codec.SCHEMA_ENCODING, data=data)
            self._schemas[name] = sid
        return sid

    def channel_id(self, key: str, cls: type[Message] | None) -> int:
        cid = self._channels.get(key)
        if cid is None:
            cid = self.writer.register_channel(topic=key, message_encoding=codec.ENCODING,
                                               schema_id=self.schema_id(cls))
            self._channels[key] = cid
        return cid

    def write(self, key: str, cls: type[Message] | None, payload: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        cid = self.channel_id(key, cls)
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        self.writer.add_message(channel_id=cid, log_time=log_time_ns, data=payload,
                                publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                sequence=seq)
        self.count += 1

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self.writer.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.finish()
            self.stream.flush()
