"""Recovering a truncated MCAP file (e.g. from a recorder killed with SIGKILL).

A file is read record by record up to the last one that is whole (a chunk counts
only if all of it is there and it decompresses and checks out); everything before
is rewritten into a new, valid, indexed file.  The recorder closes a chunk every
fraction of a second, so what is lost is at most that last fraction.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Footer, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from diffmas.recorder.reader import MAGIC, check_file

_HEAD = struct.Struct("<BQ")
OP_FOOTER = 0x02


@dataclass
class Scan:
    """What a possibly truncated file holds."""

    size: int
    whole_end: int
    """Offset just past the last complete record."""
    finalised: bool
    """The file ends with a footer and the closing magic (nothing is missing)."""
    error: str | None = None
    """Why reading stopped before the end, if it did."""


def _whole_records_end(data: bytes) -> tuple[int, bool]:
    pos = len(MAGIC)
    finalised = False
    while pos + _HEAD.size <= len(data):
        opcode, length = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + length
        if end > len(data) or opcode == 0:
            break
        pos = end
        if opcode == OP_FOOTER:
            finalised = data[pos:pos + len(MAGIC)] == MAGIC
            break
    return pos, finalised


def read_records(path: str | Path) -> tuple[Scan, list[McapRecord]]:
    """Every record (chunks opened) up to the last whole one."""
    p = check_file(path)
    data = p.read_bytes()
    end, finalised = _whole_records_end(data)
    scan = Scan(size=len(data), whole_end=end, finalised=finalised)
    out: list[McapRecord] = []
    reader = StreamReader(io.BytesIO(data[:end] if not finalised else data), validate_crcs=True)
    try:
        for rec in _records(reader):
            out.append(rec)
    except EndOfFile as exc:
        if finalised:  # a footer but the records before it do not add up
            scan.finalised = False
            scan.error = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # CRC mismatch, or a corrupt chunk (the codec's own error)
        scan.finalised = False
        scan.error = f"{type(exc).__name__}: {exc}"
    return scan, out


def _records(reader: StreamReader) -> Iterator[McapRecord]:
    # A chunk's records are yielded only once the whole chunk has been read and
    # checked, so a torn chunk contributes nothing.
    yield from reader.records


def count_messages(path: str | Path) -> int:
    """Messages in the whole records of a file that may still be being written."""
    try:
        _, records = read_records(path)
    except ValueError:
        return 0
    return sum(1 for r in records if isinstance(r, Message))


@dataclass
class Recovered:
    scan: Scan
    messages: int = 0
    channels: int = 0
    metadata: int = 0
    attachments: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)

    @property
    def lost(self) -> bool:
        """Something was (or may have been) lost: the input was not a finalised file."""
        return not self.scan.finalised or self.scan.error is not None


def recover(src: str | Path, dst: str | Path, compression: CompressionType = CompressionType.ZSTD) -> Recovered:
    scan, records = read_records(src)
    result = Recovered(scan)
    with open(dst, "wb") as f:
        w = Writer(f, compression=compression)
        header_done = False
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        topics: dict[int, str] = {}
        for rec in records:
            if not header_done:
                w.start(library="diffmas recover")
                header_done = True
            if isinstance(rec, Schema):
                if rec.id not in schema_ids:
                    schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in channel_ids:
                    channel_ids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                             schema_ids.get(rec.schema_id, 0), dict(rec.metadata))
                    topics[rec.id] = rec.topic
                    result.channels += 1
            elif isinstance(rec, Message):
                cid = channel_ids.get(rec.channel_id)
                if cid is None:
                    continue  # a message whose channel record was lost: cannot be decoded
                w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                result.messages += 1
                topic = topics[rec.channel_id]
                result.per_topic[topic] = result.per_topic.get(topic, 0) + 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
                result.metadata += 1
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                result.attachments += 1
            elif isinstance(rec, Footer):
                break
        if not header_done:
            w.start(library="diffmas recover")
        w.add_metadata("diffmas.recover", {
            "source": str(src), "source_bytes": str(scan.size), "whole_bytes": str(scan.whole_end),
            "finalised": "true" if scan.finalised else "false", "messages": str(result.messages),
            "error": scan.error or ""})
        w.finish()
    return result
