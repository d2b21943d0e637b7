"""What the recorder adds to the bus's catalog: the keys of older recordings, and each
channel's schema.

Every topic of a run, and its message type, is a row of :mod:`diffmas.bus.topics` — the
launcher's :class:`RunInfo` too (re-exported here for its importers); the recorder's
own addition is the type of protocol version 1's per-robot key (:mod:`diffmas.recorder.legacy`).
"""

from __future__ import annotations

from typing import Any

from diffmas.bus import codec
from diffmas.bus.catalog import type_for_key as _bus_type_for_key
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Message, RunSpec
from diffmas.bus.messages import RunInfo as RunInfo
from diffmas.recorder.legacy import BodyState, is_state_key


def spec_metadata(spec: RunSpec) -> dict[str, Any]:
    """The ``diffmas.run`` metadata fields a :class:`diffmas.bus.messages.RunSpec` gives."""
    return {"scenario": spec.scenario, "seed": spec.seed, "versions": spec.versions, "host": spec.host,
            "python": spec.python}


def type_for_key(keys: Keys, key: str) -> type[Message] | None:
    """The message type on ``key``: the bus catalog (:mod:`diffmas.bus.topics`), plus the
    keys of older recordings (:mod:`diffmas.recorder.legacy`)."""
    cls = _bus_type_for_key(keys, key)
    if cls is None and is_state_key(keys, key):
        return BodyState
    return cls


UNKNOWN_SCHEMA = ("diffmas.Unknown", b'{"title": "diffmas.Unknown", "type": "object"}')
"""The schema of traffic of a type this version does not know: still JSON."""


def bus_schema(cls: type[Message] | None) -> tuple[str, bytes]:
    """(schema name, JSON Schema bytes) of a bus channel carrying ``cls`` (None: unknown),
    as recordings and live views name them."""
    if cls is None:
        return UNKNOWN_SCHEMA
    return f"diffmas.{cls.__name__}", codec.json_schema_bytes(cls)
