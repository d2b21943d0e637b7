"""Which topic, and so which message type, a concrete key of a run is (for the decoders,
the recorder, replay and tools): the rows of :mod:`diffmas.bus.topics`, matched."""

from __future__ import annotations

from diffmas.bus.keys import Keys
from diffmas.bus.messages import Message
from diffmas.bus.topics import TOPICS, Topic

_FIXED: dict[str, Topic] = {row.pattern: row for row in reversed(TOPICS) if not row.fields and "*" not in row.pattern}
"""The rows without a field, by key (the first row of a key wins)."""
_PATTERNED = tuple(row for row in TOPICS if row.fields or "*" in row.pattern)


def topic_for_key(keys: Keys, key: str) -> Topic | None:
    """The row of the table concrete ``key`` of this run belongs to (the most specific), or None."""
    rel = keys.relative(key)
    if rel is None:
        return None
    fixed = _FIXED.get(rel)
    if fixed is not None:
        return fixed
    return next((row for row in _PATTERNED if row.match(rel) is not None), None)


def type_for_key(keys: Keys, key: str) -> type[Message] | None:
    """The message type published on concrete ``key`` of this run, or None."""
    row = topic_for_key(keys, key)
    return row.message if row is not None else None
