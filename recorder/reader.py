"""Reading a recording back: validation with clear errors, metadata, message streams.

Every tool that takes a ``RUN.mcap`` opens it through :func:`open_recording`, which
rejects — with the file named and a reason — a missing or empty file, a file that is
not MCAP, one that was never finalised (pointing at ``diffmas recover``), and an MCAP
file of foreign schemas (not a diffmas recording).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary

from diffmas.bus.keys import ROOT, Keys
from diffmas.recorder.writer import CHANNEL_ORIGIN

MAGIC = b"\x89MCAP0\r\n"
_STRINGS = {"run_id", "host", "python", "started"}


class BadRecording(ValueError):
    """The file cannot be used as a recording (the message names file and reason)."""


def meta_value(key: str, raw: str) -> Any:
    """Metadata values are JSON text, except a few plain strings."""
    if key in _STRINGS:
        return raw
    try:
        return json.loads(raw)
    except ValueError:
        return raw


@dataclass
class Recording:
    path: Path
    summary: Summary
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    size: int = 0

    @property
    def channels(self) -> dict[int, Channel]:
        return self.summary.channels

    @property
    def schemas(self) -> dict[int, Schema]:
        return self.summary.schemas

    def schema_name(self, channel: Channel) -> str:
        s = self.schemas.get(channel.schema_id)
        return s.name if s else ""

    def is_bus(self, channel: Channel) -> bool:
        """Recorded bus traffic (as opposed to a derived view such as foxglove/…)."""
        origin = channel.metadata.get(CHANNEL_ORIGIN)
        return origin == "bus" if origin else channel.topic.startswith(ROOT + "/")

    @property
    def run_meta(self) -> dict[str, Any]:
        return self.metadata.get("diffmas.run", {})

    @property
    def run_id(self) -> str:
        rid = self.run_meta.get("run_id")
        if isinstance(rid, str) and rid:
            return rid
        for ch in self.channels.values():
            parts = ch.topic.split("/")
            if self.is_bus(ch) and len(parts) > 2 and parts[0] == ROOT:
                return parts[1]
        raise BadRecording(f"{self.path}: no run id in its metadata or topics")

    @property
    def keys(self) -> Keys:
        return Keys(self.run_id)

    def topic_channels(self, topic: str) -> list[int]:
        return [cid for cid, ch in self.channels.items() if ch.topic == topic]

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """Messages in file order (the recorder's arrival order), optionally of some topics."""
        n = 0
        with open(self.path, "rb") as f:
            reader = make_reader(f)
            it = reader.iter_messages(topics=sorted(topics) if topics is not None else None, log_time_order=False)
            while True:
                try:
                    _schema, channel, message = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # a damaged chunk: the mcap library's or its codec's own error
                    raise BadRecording(f"{self.path}: damaged after {n} messages ({type(exc).__name__}: "
                                       f"{str(exc)[:200]}); `diffmas recover {self.path} -o FIXED.mcap` "
                                       f"saves what it holds") from None
                n += 1
                yield channel, message


def check_file(path: str | Path) -> Path:
    p = Path(path)
    if not p.exists():
        raise BadRecording(f"{p}: no such file")
    if not p.is_file():
        raise BadRecording(f"{p}: not a file")
    size = p.stat().st_size
    if size == 0:
        raise BadRecording(f"{p}: the file is empty")
    with open(p, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise BadRecording(f"{p}: not an MCAP file (it does not start with the MCAP magic bytes)")
    return p


def open_recording(path: str | Path, require_diffmas: bool = True) -> Recording:
    p = check_file(path)
    size = p.stat().st_size
    try:
        with open(p, "rb") as f:
            f.seek(-len(MAGIC), 2)
            tail = f.read()
            if tail != MAGIC:
                raise BadRecording(f"{p}: the file is truncated (it was never finalised); "
                                   f"`diffmas recover {p} -o FIXED.mcap` saves what it holds")
            f.seek(0)
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise BadRecording(f"{p}: the MCAP file has no summary section; "
                                   f"`diffmas recover {p} -o FIXED.mcap` rewrites it with one")
            metadata: dict[str, dict[str, Any]] = {}
            for md in reader.iter_metadata():
                metadata[md.name] = {k: meta_value(k, v) for k, v in md.metadata.items()}
    except BadRecording:
        raise
    # struct.error: a damaged length or offset in the summary section (the mcap library
    # unpacks records with struct and lets its error through).
    except (McapError, OSError, ValueError, EOFError, KeyError, MemoryError, struct.error) as exc:
        raise BadRecording(f"{p}: unreadable MCAP file ({type(exc).__name__}: {exc}); "
                           f"try `diffmas recover {p} -o FIXED.mcap`") from None
    rec = Recording(p, summary, metadata, size)
    if require_diffmas and not any(s.name.startswith("diffmas.") for s in summary.schemas.values()):
        names = sorted({s.name for s in summary.schemas.values()})[:5]
        raise BadRecording(f"{p}: not a diffmas recording (its schemas are {names or 'none'}; "
                           "expected diffmas.* message schemas)")
    return rec
