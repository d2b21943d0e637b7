"""One codec for the wire and for MCAP: JSON via msgspec, plus each type's JSON Schema.

A bad payload — not JSON, wrong shape, wrong type, out of range, NaN — raises the one
error type :class:`MessageError`; nodes count it and carry on.

The schema and the decoder agree both ways (``tests/bus/test_bus_schemas.py``): a payload
the schema accepts decodes, and one that decodes validates.  So an integer field takes an
integral float (``0.0``, ``3e2``: JSON Schema's ``integer``), a bytes field's base64
``pattern`` is exactly what the decoder reads, and a number must be finite (float64
bounds).  What JSON Schema cannot say (packed column lengths, fields that must agree)
is in the field's ``description``, checked where the fields are read.
"""

from __future__ import annotations

import json
import sys
from functools import cache
from typing import Any, TypeVar

import msgspec
import msgspec.inspect as mi

from diffmas.bus.messages import ALL_TYPES, Message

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


def _float_for_int(exc: Exception) -> bool:
    """Whether msgspec's error is a JSON number with a fraction or an exponent where an
    integer is wanted (``Expected `int`, got `float` - at `$.tick```)."""
    wanted, sep, _ = str(exc).partition(", got `float`")
    return bool(sep) and "int" in wanted


def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Decode ``payload`` as ``cls``; raise :class:`MessageError` on anything wrong.

    An integral float (``0.0``, ``1e3``) in an integer field is that integer, as JSON
    Schema has it; ``0.5`` there is refused."""
    try:
        return _decoder(cls).decode(payload)
    except msgspec.ValidationError as exc:
        if not _float_for_int(exc):
            raise MessageError(f"bad {cls.__name__} payload: {exc}") from None
    except msgspec.DecodeError as exc:
        raise MessageError(f"bad {cls.__name__} payload: {exc}") from None
    # The slow path, only for a payload the strict decoder refused for a float where it
    # wants an integer (the fast path above is untouched): the same document with every
    # integral float in an integer field made that integer, decoded strictly again.
    try:
        doc = msgspec.json.decode(payload)
        return _decoder(cls).decode(_encoder.encode(_integral(_type_info(cls), doc)))
    except msgspec.DecodeError as exc:
        hint = " (an integer field takes only integral numbers)" if _float_for_int(exc) else ""
        raise MessageError(f"bad {cls.__name__} payload: {exc}{hint}") from None


@cache
def _type_info(cls: type[Message]) -> mi.Type:
    return mi.type_info(cls)


def _integral(t: mi.Type, value: Any) -> Any:
    """``value`` (decoded JSON) with every integral float where ``t`` wants an int made an int."""
    if isinstance(t, mi.Metadata):
        t = t.type
    if isinstance(t, mi.IntType):
        return int(value) if type(value) is float and value.is_integer() else value  # not inf, not NaN
    if type(value) is dict:
        if isinstance(t, mi.StructType):
            fields = {f.encode_name: f.type for f in t.fields}
            return {k: _integral(fields[k], v) if k in fields else v for k, v in value.items()}
        if isinstance(t, mi.DictType):
            return {k: _integral(t.value_type, v) for k, v in value.items()}
    if type(value) is list:
        if isinstance(t, (mi.ListType, mi.VarTupleType, mi.SetType, mi.FrozenSetType)):
            return [_integral(t.item_type, v) for v in value]
        if isinstance(t, mi.TupleType):
            return [_integral(it, v) for it, v in zip(t.item_types, value)] + value[len(t.item_types):]
    if isinstance(t, mi.UnionType):
        # msgspec allows one member per JSON kind (one int-like, one array-like, one
        # object-like): the member that changes the value is the one it decodes as.
        if type(value) is float and any(isinstance(m, mi.FloatType) for m in t.types):
            return value
        for member in t.types:
            changed = _integral(member, value)
            if changed is not value:
                return changed
    return value


DRAFT = "https://json-schema.org/draft/2020-12/schema"
"""The dialect of every schema (``prefixItems`` is 2020-12's)."""

BASE64 = r"^(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?$(?!\n)"
"""What the decoder reads as a bytes field: standard base64 (``+/``), padded to whole
4-character groups, nothing else (no line breaks, no blanks, no URL-safe ``-_``); the
unused low bits of the last character are not checked.  ``(?!\\n)``: in Python's regular
expressions ``$`` also matches before a final newline; JSON Schema's (ECMA-262) do not."""

FLOAT_MAX = sys.float_info.max
"""The largest finite float64: a JSON number beyond ±this is infinite, which the decoder refuses."""


def _tighten(schema: dict[str, Any]) -> None:
    """Add to msgspec's schema, in place, the rules of the decoder it leaves out: the
    base64 ``pattern`` of every bytes field and the finite bounds of every number."""
    if schema.get("contentEncoding") == "base64":
        schema["pattern"] = BASE64
    if schema.get("type") == "number":
        if "minimum" not in schema and "exclusiveMinimum" not in schema:
            schema["minimum"] = -FLOAT_MAX
        if "maximum" not in schema and "exclusiveMaximum" not in schema:
            schema["maximum"] = FLOAT_MAX
    for key in ("items", "additionalProperties"):
        if isinstance(schema.get(key), dict):
            _tighten(schema[key])
    for key in ("prefixItems", "anyOf"):
        for sub in schema.get(key, ()):
            _tighten(sub)
    for key in ("properties", "$defs"):
        for sub in schema.get(key, {}).values():
            _tighten(sub)


@cache
def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``cls``, self-contained (definitions inlined
    under $defs): exactly the payloads :func:`decode` accepts."""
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
    schema = {"$schema": DRAFT, **schema, "title": f"diffmas.{cls.__name__}"}
    _tighten(schema)
    # Through JSON once: a tuple default such as () becomes the list JSON has.
    return msgspec.json.decode(msgspec.json.encode(schema))


def json_schema_bytes(cls: type[Message]) -> bytes:
    return json.dumps(json_schema(cls), sort_keys=True).encode()


def type_by_name(name: str) -> type[Message]:
    for cls in ALL_TYPES:
        if cls.__name__ == name:
            return cls
    raise KeyError(name)
