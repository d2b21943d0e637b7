"""Messages the recorder itself understands beyond the bus's own (bus/messages.py).

:class:`RunInfo` travels launcher → recorder on ``Keys.diag("run")`` once the run's
results are in: what only the launcher knows (its wall times, the OS processes that
hosted agents), so that the recording alone rebuilds ``metrics.json``.  On it the
recorder writes the ``diffmas.result`` metadata record and finalises its file.
"""

from __future__ import annotations

from typing import Annotated, Any

from msgspec import Meta

from diffmas.bus import codec
from diffmas.bus.catalog import type_for_key as _bus_type_for_key
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Message, RunSpec
from diffmas.recorder.legacy import BodyState, is_state_key


class RunInfo(Message, frozen=True):
    """Launcher → recorder: the run is over; these are its launcher-side facts."""

    agent_processes: Annotated[int, Meta(ge=0)]
    wall: dict[str, float]
    """Wall seconds: ``startup``, ``sim`` and ``total`` (so far) of the launcher."""
    agent_pids: dict[str, int] = {}


def spec_metadata(spec: RunSpec) -> dict[str, Any]:
    """The ``diffmas.run`` metadata fields a :class:`diffmas.bus.messages.RunSpec` gives."""
    return {"scenario": spec.scenario, "seed": spec.seed, "versions": spec.versions, "host": spec.host,
            "python": spec.python}


def type_for_key(keys: Keys, key: str) -> type[Message] | None:
    """The message type on ``key``: the bus catalog, plus the recorder's own keys and
    those of older recordings (:mod:`diffmas.recorder.legacy`)."""
    cls = _bus_type_for_key(keys, key)
    if cls is None and key == keys.diag("run"):
        return RunInfo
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
