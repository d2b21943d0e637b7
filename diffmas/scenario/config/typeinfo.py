"""What a msgspec schema says about a key: its type, bounds and unit, in words.

The bounds and units of every key live in the ``msgspec.Meta`` of the Struct fields
(:func:`meta` puts the unit in ``extra``); everything here reads them from
``msgspec.inspect`` type info, so messages and the key reference cannot drift from
the validator.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import msgspec
import msgspec.inspect as mi
from msgspec import Meta

from diffmas.scenario.config.errors import KeyPath, entries, fmt_num, fmt_value


def meta(description: str, unit: str | None = None, **constraints: Any) -> Meta:
    """A field's Meta: constraints, a description, and its unit in ``extra``."""
    extra = {"unit": unit} if unit else None
    return Meta(description=description, extra=extra, **constraints)


def unwrap(t: mi.Type) -> tuple[mi.Type, dict[str, Any]]:
    """Strip Metadata wrappers; return the bare type and merged extra info."""
    info: dict[str, Any] = {}
    while isinstance(t, mi.Metadata):
        info.update(t.extra or {})
        if t.extra_json_schema and "description" in t.extra_json_schema:
            info.setdefault("description", t.extra_json_schema["description"])
        t = t.type
    return t, info


def non_none(t: mi.Type) -> list[mi.Type]:
    """Members of a (possibly union) type other than None."""
    t, _ = unwrap(t)
    if isinstance(t, mi.UnionType):
        return [m for m in t.types if not isinstance(unwrap(m)[0], mi.NoneType)]
    return [t]


def fields(t: mi.StructType) -> dict[str, mi.Field]:
    """A Struct's fields by their name in the file."""
    return {f.encode_name: f for f in t.fields}


def field_default(f: mi.Field) -> Any:
    """A field's default value, or NODEFAULT if it is required."""
    if f.default_factory is not msgspec.NODEFAULT:
        return f.default_factory()
    return f.default


def step(t: mi.Type, seg: str | int) -> mi.Type | None:
    """The type found one path segment below type ``t`` (None: no such key)."""
    for m in non_none(t):
        m, _ = unwrap(m)
        if isinstance(seg, str) and isinstance(m, mi.StructType):
            f = fields(m).get(seg)
            return f.type if f else None
        if isinstance(seg, int) and isinstance(m, mi.VarTupleType):
            return m.item_type
        if isinstance(seg, int) and isinstance(m, mi.TupleType):
            return m.item_types[seg] if 0 <= seg < len(m.item_types) else None
    return None


def unit_of(t: mi.Type) -> str | None:
    """The unit recorded in a type's Meta (or in a union member's), if any."""
    unit = unwrap(t)[1].get("unit")
    for m in non_none(t):
        unit = unit or unwrap(m)[1].get("unit")
    return unit


def type_at(schema: mi.StructType, path: KeyPath) -> tuple[mi.Type | None, str | None]:
    """Type at ``path`` in ``schema``, and the innermost unit on the way (None, unit: no such key)."""
    t: mi.Type | None = schema
    unit = None
    for seg in path:
        t = step(t, seg) if t is not None else None
        if t is None:
            return None, unit
        unit = unit_of(t) or unit
    return t, unit


def all_keys(t: mi.StructType, prefix: KeyPath = ()) -> Iterator[KeyPath]:
    """Every valid key path of a schema (array items as index 0)."""
    for f in t.fields:
        path = prefix + (f.encode_name,)
        yield path
        for m in non_none(f.type):
            m = unwrap(m)[0]
            if isinstance(m, mi.StructType):
                yield from all_keys(m, path)
            elif isinstance(m, mi.VarTupleType):
                item = unwrap(m.item_type)[0]
                if isinstance(item, mi.StructType):
                    yield from all_keys(item, path + (0,))


def bounds(t: mi.Type) -> str:
    """Constraint text of a bare type: '> 0', 'in [2, 2048]', 'non-empty', ..."""
    if isinstance(t, (mi.FloatType, mi.IntType)):
        lo = (t.ge, "[") if t.ge is not None else ((t.gt, "(") if t.gt is not None else None)
        hi = (t.le, "]") if t.le is not None else ((t.lt, ")") if t.lt is not None else None)
        if lo and hi:
            return f"in {lo[1]}{fmt_num(lo[0])}, {fmt_num(hi[0])}{hi[1]}"
        if lo:
            return f"{'>=' if lo[1] == '[' else '>'} {fmt_num(lo[0])}"
        if hi:
            return f"{'<=' if hi[1] == ']' else '<'} {fmt_num(hi[0])}"
    if isinstance(t, mi.LiteralType):
        return "one of " + ", ".join(fmt_value(v) for v in t.values)
    if isinstance(t, mi.StrType) and t.min_length:
        return "non-empty"
    if isinstance(t, mi.VarTupleType) and t.min_length:
        return f"at least {entries(t.min_length)}"
    return ""


def describe(t: mi.Type, with_bounds: bool = True) -> str:
    """What a value of type ``t`` looks like, in TOML words (None is not TOML)."""
    members = non_none(t)
    if len(members) > 1:
        return " or ".join(describe(m, with_bounds) for m in members)
    t = unwrap(members[0])[0]
    b = bounds(t) if with_bounds or isinstance(t, mi.LiteralType) else ""
    if isinstance(t, mi.FloatType):
        return "a number" + (f" {b}" if b else "")
    if isinstance(t, mi.IntType):
        return "an integer" + (f" {b}" if b else "")
    if isinstance(t, mi.BoolType):
        return "true or false"
    if isinstance(t, mi.LiteralType):
        return b
    if isinstance(t, mi.StrType):
        return f"a {b} string" if b else "a string"
    if isinstance(t, mi.TupleType):
        return f"an array of {len(t.item_types)} numbers"
    if isinstance(t, mi.VarTupleType):
        item = unwrap(t.item_type)[0]
        what = "tables" if isinstance(item, mi.StructType) else (
            "[x, y] pairs" if isinstance(item, mi.TupleType) else "values"
        )
        return f"an array of {what}" + (f" ({b})" if b else "")
    if isinstance(t, (mi.StructType, mi.DictType)):
        return "a table"
    return "a valid value"


def type_name(t: mi.Type) -> str:
    """Short TOML type name of a bare type, for the key reference."""
    if isinstance(t, mi.VarTupleType):
        item = unwrap(t.item_type)[0]
        return "array of tables" if isinstance(item, mi.StructType) else f"array of {type_name(item)}"
    if isinstance(t, mi.TupleType):
        return "[x, y]"
    names = {mi.FloatType: "float", mi.IntType: "integer", mi.BoolType: "boolean",
             mi.StrType: "string", mi.LiteralType: "string", mi.DictType: "table"}
    return names.get(type(t), "value")


def kind(v: Any) -> str:
    """The kind of a (TOML/JSON) value, for 'got ...' text."""
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, (list, tuple)):
        return f"an array of {entries(len(v))}"
    if isinstance(v, Mapping):
        return "a table"
    if v is None:
        return "null"
    return f"a {type(v).__name__}"


def _base_ok(v: Any, t: mi.Type) -> bool:
    """Whether ``v`` has the right shape for bare type ``t`` (constraints aside)."""
    if isinstance(t, mi.FloatType):
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if isinstance(t, mi.IntType):
        return isinstance(v, int) and not isinstance(v, bool)
    if isinstance(t, mi.BoolType):
        return isinstance(v, bool)
    if isinstance(t, (mi.StrType, mi.LiteralType)):
        return isinstance(v, str)
    if isinstance(t, mi.TupleType):
        return isinstance(v, (list, tuple)) and len(v) == len(t.item_types)
    if isinstance(t, mi.VarTupleType):
        return isinstance(v, (list, tuple))
    if isinstance(t, (mi.StructType, mi.DictType)):
        return isinstance(v, Mapping)
    if isinstance(t, mi.NoneType):
        return v is None
    return False


def _violates(v: Any, t: mi.Type) -> bool:
    """Whether a right-shaped ``v`` breaks a constraint of ``t``."""
    if isinstance(t, (mi.FloatType, mi.IntType)):
        if isinstance(v, float) and math.isnan(v):
            return True
        return (
            (t.ge is not None and v < t.ge)
            or (t.gt is not None and v <= t.gt)
            or (t.le is not None and v > t.le)
            or (t.lt is not None and v >= t.lt)
        )
    if isinstance(t, mi.LiteralType):
        return v not in t.values
    if isinstance(t, (mi.StrType, mi.VarTupleType)):
        return (t.min_length is not None and len(v) < t.min_length) or (
            t.max_length is not None and len(v) > t.max_length
        )
    return False


def unit_text(unit: str | None) -> str:
    """' (unit)', or nothing."""
    return f" ({unit})" if unit else ""


def problem(v: Any, t: mi.Type, unit: str | None, reason: str) -> str:
    """Why value ``v`` is not acceptable for type ``t`` (``reason``: msgspec's words)."""
    for m in non_none(t):
        m = unwrap(m)[0]
        if _base_ok(v, m):
            if _violates(v, m):
                if isinstance(m, mi.VarTupleType):
                    return f"must have {bounds(m)}"
                return f"must be {bounds(m)}{unit_text(unit)}"
            return f"invalid value ({reason})"
    return f"expected {describe(t)}{unit_text(unit)}, got {kind(v)}"
