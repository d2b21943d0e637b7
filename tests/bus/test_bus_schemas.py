"""The published JSON Schemas agree with the decoder, both ways, for every message type.

(a) Every payload a type's schema accepts — generated from the schema itself by
hypothesis-jsonschema, also with its integers written as integral floats — decodes with
:func:`diffmas.bus.codec.decode`.  (b) Every payload the decoder accepts — valid messages from
tests/strategies.py, encoded, also with their integers written as integral floats —
validates against the schema (jsonschema's Draft 2020-12 validator).

Nothing is filtered on either side.  The rules a schema cannot state (packed column
lengths that depend on the mesh, columns that must have one length, known/known_seq
entry by entry) are in its descriptions; the decoder does not check them either: the
messages' helpers do, where the fields are read (``Tick.readings``, ``AgentTick.heard``,
``AgentTick.expected``), so they take no part in this agreement.
"""

from __future__ import annotations

import json
import re
from functools import cache
from typing import Any

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_jsonschema import from_schema

from diffmas.bus.codec import BASE64, DRAFT, FLOAT_MAX, MessageError, decode, encode, json_schema
from diffmas.bus.messages import ALL_TYPES, Beacon, Command, Done, Message, Start, Tick
from tests.strategies import message_strategy

# 30-60 examples per type and direction keep the file near 30 s on a 2-core machine.
AGREE = settings(max_examples=40, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
EXACT = 2**53
"""Integers up to this written as floats are the same number."""


def _draft7(node: Any) -> Any:
    """``node`` with 2020-12's tuple form (``prefixItems`` + ``items``) spelled as draft 7's
    (``items`` list + ``additionalItems``), the only one hypothesis-jsonschema 0.23 knows
    (given ``prefixItems`` it sees ``items: false`` and makes no 2-vector at all).  The two
    say the same thing; only the generator reads the rewritten copy, the validator reads
    the published schema."""
    if isinstance(node, list):
        return [_draft7(x) for x in node]
    if not isinstance(node, dict):
        return node
    out = {k: _draft7(v) for k, v in node.items() if k not in ("prefixItems", "$schema")}
    if "prefixItems" in node:
        out["items"] = _draft7(node["prefixItems"])
        out["additionalItems"] = _draft7(node.get("items", True))
    return out


@cache
def _from_schema(cls: type[Message]) -> st.SearchStrategy[Any]:
    return from_schema(_draft7(json_schema(cls)))


@cache
def _validator(cls: type[Message]) -> jsonschema.Draft202012Validator:
    # No schema uses "format" (test_every_schema_is_2020_12_and_uses_no_format), so a
    # format checker would check nothing.
    return jsonschema.Draft202012Validator(json_schema(cls))


def _as_floats(doc: Any) -> Any:
    """``doc`` with every integer (not bools) of at most 2**53 written as a float: the same
    number, which JSON Schema's ``integer`` accepts and so must the decoder."""
    if isinstance(doc, dict):
        return {k: _as_floats(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_as_floats(v) for v in doc]
    if type(doc) is int and abs(doc) <= EXACT:
        return float(doc)
    return doc


def _dump(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=False).encode()


def test_every_schema_is_2020_12_and_uses_no_format():
    for cls in ALL_TYPES:
        schema = json_schema(cls)
        assert schema["$schema"] == DRAFT
        jsonschema.Draft202012Validator.check_schema(schema)
        assert '"format"' not in json.dumps(schema)


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
@AGREE
@given(data=st.data())
def test_what_the_schema_accepts_decodes(cls, data):
    doc = data.draw(_from_schema(cls), label="doc")
    assert _validator(cls).is_valid(doc)  # the generator reads the schema right
    msg = decode(cls, _dump(doc))
    _validator(cls).validate(json.loads(encode(msg)))
    floats = _as_floats(doc)
    assert _validator(cls).is_valid(floats)
    assert decode(cls, _dump(floats)) == msg


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
@AGREE
@given(data=st.data())
def test_what_the_decoder_accepts_validates(cls, data):
    msg = data.draw(message_strategy(cls), label="msg")
    doc = json.loads(encode(msg))
    _validator(cls).validate(doc)
    floats = _as_floats(doc)
    _validator(cls).validate(floats)
    back = decode(cls, _dump(floats))
    assert back == msg
    for name in cls.__struct_fields__:  # an int field gives an int back, a float field a float
        assert type(getattr(back, name)) is type(getattr(msg, name))


B64_CHARS = "AQgw+/=\n -_"


@settings(max_examples=300, deadline=None)
@given(st.text(B64_CHARS, max_size=10) | st.text(B64_CHARS[:5], max_size=12))
def test_the_base64_pattern_is_exactly_what_the_decoder_reads(text):
    """msgspec's bytes: standard alphabet, padded to whole groups, no blanks or newlines."""
    doc = {"tick": 0, "t": 0.0, "live": [], "sensors": text}
    try:
        decode(Tick, _dump(doc))
        decoded = True
    except MessageError:
        decoded = False
    assert bool(re.search(BASE64, text)) == decoded == _validator(Tick).is_valid(doc), text


@pytest.mark.parametrize("text, ok", [
    ("", True), ("AA==", True), ("AB==", True), ("AAA=", True), ("AAAA", True), ("+/+/", True),
    ("AA", False), ("AA=", False), ("AAA", False), ("A===", False), ("AAAA=", False), ("AAAA\n", False),
    (" AAAA", False), ("AA\nAA", False), ("-_-_", False), ("AA==AA==", False),
])
def test_base64_padding_rules(text, ok):
    doc = {"tick": 0, "t": 0.0, "live": [], "sensors": text}
    assert _validator(Tick).is_valid(doc) is ok
    if ok:
        decode(Tick, _dump(doc))
    else:
        with pytest.raises(MessageError):
            decode(Tick, _dump(doc))


BEACON = '{"agent": %s, "seq": %s, "t": %s, "position": [%s, 0.5]}'


@pytest.mark.parametrize("agent, seq, t, x, ok", [
    ("3", "0.0", "0.0", "0.5", True),
    ("3.0", "1e2", "0", "1", True),  # integral floats are integers; an integer is a number
    ("1e6", "0", "0", "-0.0", True),  # the largest robot id, written as a float
    ("1000000.5", "0", "0", "0.5", False),
    ("1.000001e6", "0", "0", "0.5", False),  # over the largest robot id
    ("-0.0", "0", "0", "0.5", True),  # -0.0 is the integer 0
    ("3", "0.5", "0", "0.5", False),
    ("3", "-1.0", "0", "0.5", False),
    ("3", "1e400", "0", "0.5", False),  # beyond float64: infinite
    ("3", "0", "1e400", "0.5", False),
    ("3", "0", "0", "-1e400", False),
    ("3", "0", "1.7976931348623157e308", "-1.7976931348623157e308", True),
    ("3", "0", "-0.1", "0.5", False),
    ("true", "0", "0", "0.5", False),
])
def test_schema_and_decoder_agree_on_numbers(agent, seq, t, x, ok):
    payload = (BEACON % (agent, seq, t, x)).encode()
    assert _validator(Beacon).is_valid(json.loads(payload)) is ok
    if ok:
        b = decode(Beacon, payload)
        assert type(b.agent) is int and type(b.seq) is int and type(b.t) is float
    else:
        with pytest.raises(MessageError):
            decode(Beacon, payload)


def test_an_integral_float_is_an_integer_and_a_fraction_is_refused():
    tick = decode(Tick, b'{"tick": 0.0, "t": 0, "live": [2.0, 1e1], "sensors": ""}')
    assert tick.tick == 0 and type(tick.tick) is int and tick.live == (2, 10) and all(type(i) is int for i in tick.live)
    with pytest.raises(MessageError, match=re.escape("bad Tick payload: Expected `int`, got `float` - at `$.tick` "
                                                     "(an integer field takes only integral numbers)")):
        decode(Tick, b'{"tick": 0.5, "t": 0, "live": [], "sensors": ""}')
    with pytest.raises(MessageError, match=re.escape("at `$.live[1]`")):  # one bad entry among good ones
        decode(Tick, b'{"tick": 0.0, "t": 0, "live": [1.0, 1.5], "sensors": ""}')
    with pytest.raises(MessageError, match=re.escape("Expected `str`, got `float` - at `$.expect[0]`")):
        decode(Start, b'{"expect": [1.0], "wall_time": 0}')  # no int wanted: no hint


def test_integral_floats_reach_nested_and_optional_integers():
    done = decode(Done, b'{"t": 0, "ticks": 3.0, "dropped": {"1": 2.0}, "rejected": 0e0,'
                        b' "comm": {"transmitted": 5.0, "heard": {"1": 1e2}}}')
    assert (done.ticks, done.dropped, done.rejected) == (3, {"1": 2}, 0)
    assert done.comm is not None and (done.comm.transmitted, done.comm.heard) == (5, {"1": 100})
    assert type(done.comm.transmitted) is int and type(done.dropped["1"]) is int


def test_a_command_of_only_the_mandatory_fields_decodes():
    cmd = decode(Command, b'{"tick": 3, "t": 0.6, "agent": 1, "acceleration": [0.1, -0.2], "spray": 0.0}')
    assert (cmd.tick, cmd.agent, cmd.acceleration, cmd.spray) == (3, 1, (0.1, -0.2), 0.0)
    # Every diagnostic reads "not given": no target, nothing heard or known, no cell.
    assert (cmd.target, cmd.cell_size, cmd.heard, cmd.known, cmd.known_seq, cmd.cell) == ((), 0, 0, (), (), b"")
    assert json_schema(Command)["required"] == ["tick", "t", "agent", "acceleration", "spray"]
    for missing in ("tick", "t", "agent", "acceleration", "spray"):
        doc = {"tick": 3, "t": 0.6, "agent": 1, "acceleration": [0.1, -0.2], "spray": 0.0}
        del doc[missing]
        assert not _validator(Command).is_valid(doc)
        with pytest.raises(MessageError, match=f"missing required field `{missing}`"):
            decode(Command, _dump(doc))


def test_float_bounds_are_float64s():
    assert FLOAT_MAX == 1.7976931348623157e308
    props = json_schema(Beacon)["properties"]
    assert props["t"] == {"description": "simulated time, s", "type": "number", "minimum": 0.0, "maximum": FLOAT_MAX}
    assert props["position"]["prefixItems"][0] == {"type": "number", "minimum": -FLOAT_MAX, "maximum": FLOAT_MAX}


def test_the_schemas_verb_writes_these_schemas(tmp_path):
    from diffmas.cli.schemas import write_schemas

    write_schemas(tmp_path)
    for cls in ALL_TYPES:
        assert json.loads((tmp_path / f"{cls.__name__}.json").read_text()) == json_schema(cls)
