"""One codec for the wire and for MCAP: JSON via msgspec, plus each type's JSON Schema.

A bad payload — not JSON, wrong shape, wrong type, out of range, NaN — raises the one
error type :class:`MessageError`; nodes count it and carry on.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any, TypeVar

import msgspec

from .messages import ALL_TYPES, Message

M = TypeVar("M", bound=Message)

ENCODING = "json"
"""MCAP message encoding of every channel."""
SCHEMA_ENCODING = "jsonschema"
"""MCAP schema encoding of every channel."""

_encoder = msgspec.json.Encoder()


class MessageError(ValueError):
    """A payload that does not decode to the expected message type."""


def encode(msg: Message) -> bytes:
    """Encode ``msg`` to JSON bytes (floats round-trip exactly)."""
    return _encoder.encode(msg)


def encoded_once(value: bytes) -> msgspec.Raw:
    """``value`` encoded (a bytes field: base64 text), to put in a field of many messages.

    ``encode(Outer(field=encoded_once(v)))`` is byte for byte ``encode(Outer(field=v))``:
    a sender that puts one large value into many payloads (the plant: the tick's readings
    into every robot's AgentTick) encodes it once instead of once per payload.
    """
    return msgspec.Raw(_encoder.encode(value))


@cache
def _decoder(cls: type[M]) -> msgspec.json.Decoder[M]:
    return msgspec.json.Decoder(cls)


def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Decode ``payload`` as ``cls``; raise :class:`MessageError` on anything wrong."""
    try:
        return _decoder(cls).decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise MessageError(f"bad {cls.__name__} payload: {exc}") from None


@cache
def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON Schema of ``cls``, self-contained (definitions inlined under $defs)."""
    schema = msgspec.json.schema(cls)
    if "$ref" in schema:
        # msgspec puts the type itself under $defs; hoist it so the top level
        # describes the message directly (what MCAP viewers expect).
        name = schema["$ref"].rsplit("/", 1)[-1]
        defs = dict(schema.get("$defs", {}))
        top = dict(defs.pop(name))
        if defs:
            top["$defs"] = defs
        schema = top
    schema["title"] = f"diffmas.{cls.__name__}"
    # Through JSON once: a tuple default such as () becomes the list JSON has.
    return msgspec.json.decode(msgspec.json.encode(schema))


def json_schema_bytes(cls: type[Message]) -> bytes:
    return json.dumps(json_schema(cls), sort_keys=True).encode()


def type_by_name(name: str) -> type[Message]:
    for cls in ALL_TYPES:
        if cls.__name__ == name:
            return cls
    raise KeyError(name)
