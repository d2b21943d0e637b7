"""Hypothesis strategies of valid bus messages, shared by the codec tests and the fuzzers."""

from __future__ import annotations

import math

import msgspec
import msgspec.inspect as mi
from hypothesis import strategies as st

# --- strategies of valid messages ---------------------------------------------------
# Derived from each Struct's own definition (msgspec.inspect), so a field added later is
# covered automatically; an unknown kind of field type fails loudly.
INT64_MAX = 2**63 - 1
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), INT64_MAX) | st.text(max_size=10)
    | st.floats(allow_nan=False, allow_infinity=False),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8)


def strategy_for(t) -> st.SearchStrategy:
    if isinstance(t, mi.Metadata):
        return strategy_for(t.type)
    if isinstance(t, mi.IntType):
        lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else -(2**63))
        hi = t.le if t.le is not None else (t.lt - 1 if t.lt is not None else INT64_MAX)
        return st.integers(lo, hi)
    if isinstance(t, mi.FloatType):
        assert t.gt is None and t.lt is None and t.multiple_of is None
        # finite only (JSON has no NaN/Inf); includes -0.0, subnormals and huge values
        return st.floats(min_value=t.ge, max_value=t.le, allow_nan=False, allow_infinity=False)
    if isinstance(t, mi.StrType):
        assert t.pattern is None
        return st.text(max_size=20)
    if isinstance(t, mi.BoolType):
        return st.booleans()
    if isinstance(t, mi.LiteralType):
        return st.sampled_from(t.values)
    if isinstance(t, mi.BytesType):
        return st.binary(max_size=20)
    if isinstance(t, mi.NoneType):
        return st.none()
    if isinstance(t, mi.UnionType):
        return st.one_of(*(strategy_for(x) for x in t.types))
    if isinstance(t, mi.VarTupleType):  # within its bounds (a Command's target: 0 to 2 numbers)
        lo = t.min_length or 0
        return st.lists(strategy_for(t.item_type), min_size=lo,
                        max_size=max(lo, min(6, t.max_length if t.max_length is not None else 6))).map(tuple)
    if isinstance(t, mi.TupleType):
        return st.tuples(*(strategy_for(x) for x in t.item_types))
    if isinstance(t, mi.DictType):
        return st.dictionaries(strategy_for(t.key_type), strategy_for(t.value_type), max_size=5)
    if isinstance(t, mi.StructType):  # a nested message (Beacon inside BodyState)
        return message_strategy(t.cls)
    if isinstance(t, mi.AnyType):  # any JSON value (the resolved scenario in RunSpec)
        return JSON_VALUES
    raise TypeError(f"no strategy for field type {t!r}: add one here")


def message_strategy(cls) -> st.SearchStrategy:
    info = mi.type_info(cls)
    fields = {}
    for f in info.fields:
        s = strategy_for(f.type)
        if f.required:
            fields[f.name] = s
        elif f.default_factory is not msgspec.NODEFAULT:  # e.g. a {} default
            fields[f.name] = st.one_of(st.builds(f.default_factory), s)
        else:
            fields[f.name] = st.one_of(st.just(f.default), s)
    return st.fixed_dictionaries(fields).map(lambda kw: cls(**kw))


def all_finite(obj: object) -> bool:
    """Whether every float inside ``obj`` (a message, dict, list) is finite."""
    if isinstance(obj, msgspec.Struct):
        return all_finite(msgspec.structs.asdict(obj))
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(all_finite(v) for v in obj)
    return True
