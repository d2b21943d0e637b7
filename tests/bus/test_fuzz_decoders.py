"""Fuzzing every decoder of bus/ (hypothesis), and the nodes that use them.

Nothing may escape but the documented error (:class:`diffmas.bus.codec.MessageError`); the key
and attachment parsers never raise at all; and a node fed arbitrary payloads — or valid
messages with arbitrary contents — on every key it subscribes to counts and skips them,
never raises.  (The byte-level fuzzing of each message type is in test_bus_codec.py.)
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffmas.agents.node import AgentNode
from diffmas.bus import codec
from diffmas.bus.attachment import parse_attachment
from diffmas.bus.catalog import type_for_key
from diffmas.bus.keys import Keys
from diffmas.bus.messages import ALL_TYPES, Message
from diffmas.bus.rejects import Rejects
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.runs.assembly import assemble
from diffmas.runs.collector import Collector
from diffmas.scenario.root import load_scenario
from tests.handshake import join
from tests.helpers import PAPER
from tests.malformed import decodes, expected_rejects
from tests.strategies import all_finite, message_strategy

FUZZ = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KEYS = Keys("fz")

# JSON documents of any shape: what a foreign publisher may send.
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=20,
)
field_names = st.sampled_from(sorted({f for cls in ALL_TYPES for f in cls.__struct_fields__}))
# Objects whose keys are real field names: they get past "unknown field" to the validation.
json_objects = st.dictionaries(field_names, json_values, max_size=8)
any_message = st.one_of(*(message_strategy(cls) for cls in ALL_TYPES))


def _decode_or_error(cls: type[Message], payload: bytes) -> None:
    try:
        out = codec.decode(cls, payload)
    except codec.MessageError:
        return
    assert isinstance(out, cls)
    assert all_finite(out)


@FUZZ
@given(st.sampled_from(ALL_TYPES), st.one_of(json_values, json_objects))
def test_any_json_document_decodes_or_raises_message_error(cls, doc):
    _decode_or_error(cls, json.dumps(doc).encode())


@FUZZ
@given(st.sampled_from(ALL_TYPES), any_message)
def test_a_message_of_another_type_decodes_or_raises_message_error(cls, msg):
    _decode_or_error(cls, codec.encode(msg))


@FUZZ
@given(st.sampled_from(ALL_TYPES), any_message, st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999", "-1e400",
                                                                   "nan", "inf"]), st.data())
def test_a_non_finite_number_anywhere_is_rejected(cls, msg, literal, data):
    """Replacing any number of a valid encoding by a non-finite literal never decodes."""
    text = codec.encode(msg).decode()
    spots = [i + 1 for i, ch in enumerate(text[:-1]) if ch in ":,[" and (text[i + 1].isdigit() or text[i + 1] == "-")]
    if not spots:
        return
    i = data.draw(st.sampled_from(spots))
    j = i
    while text[j] not in ",]}":
        j += 1
    with pytest.raises(codec.MessageError):
        codec.decode(type(msg), (text[:i] + literal + text[j:]).encode())


@FUZZ
@given(st.one_of(st.none(), st.binary(max_size=40)))
def test_parse_attachment_never_raises(att):
    out = parse_attachment(att)
    assert out is None or (len(att) in (16, 24) and all(isinstance(x, int) and x >= 0 for x in out))


key_chunks = st.sampled_from(["diffmas", "fz", "agent", "alive", "ready", "clock", "tick", "cmd", "state", "3",
                              "pid12", "pid", "-1", "٣", "0" * 30, "", "**", "*", "diag", "rejected"])
keys_text = st.one_of(st.text(max_size=60), st.lists(key_chunks, max_size=7).map("/".join))


@FUZZ
@given(keys_text)
def test_key_parsers_never_raise(key):
    tok = KEYS.parse_token(key)
    assert tok is None or (tok[0] in ("alive", "ready") and tok[3] >= 0)
    agent = KEYS.agent_of(key)
    assert agent is None or agent >= 0
    assert isinstance(KEYS.kind(key), str) and len(KEYS.kind(key)) <= 67
    cls = type_for_key(KEYS, key)
    assert cls is None or cls in ALL_TYPES


@FUZZ
@given(st.sampled_from(ALL_TYPES), st.binary(max_size=100), keys_text)
def test_rejects_decode_counts_what_it_refuses(cls, payload, key):
    rej = Rejects(KEYS, "agent/0")
    out = rej.decode(cls, key, payload)
    assert (out is None) == (rej.total == 1)
    assert rej.report().total == rej.total


# --- the nodes: fed anything on every key they subscribe to ----------------------------
_A = assemble(load_scenario(PAPER / "grouping-2x2-mobile.toml"))
NODE_KEYS = [KEYS.start, KEYS.tick, KEYS.done, KEYS.status, KEYS.rejected, KEYS.shutdown, KEYS.diag_comm,
             *(KEYS.cmd(i) for i in range(4)), *(KEYS.agent_tick(i) for i in range(4)), KEYS.cmd(7), KEYS.agent_tick(99)]


def _nodes():
    hub = MemoryHub()
    plant = _A.plant_node(MemoryBus(hub), KEYS, expect=set())
    agents = [AgentNode(MemoryBus(hub), KEYS, i, _A.control, _A.sensors_xy) for i in range(4)]
    collector = Collector(MemoryBus(hub), KEYS)
    return hub, plant, agents, collector


payloads = st.one_of(st.binary(max_size=300), json_values.map(lambda d: json.dumps(d).encode()),
                     any_message.map(codec.encode))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(NODE_KEYS), payloads), min_size=1, max_size=40), st.booleans())
def test_nodes_survive_anything_on_their_keys(msgs, started):
    """Arbitrary payloads and valid messages of any content, before or during a run."""
    hub, plant, agents, collector = _nodes()
    if started:
        join(hub, KEYS, [0])  # the plant starts at once (expect = {})
        hub.run(10_000)
    with np.errstate(all="ignore"):  # absurd but valid numbers may overflow inside the cores
        for key, payload in msgs:
            MemoryBus(hub).publish(key, payload)
        hub.run(100_000)
    # Every payload that is not a message of its key's type is counted by each subscriber
    # (valid messages that do not fit the run may be counted too).
    junk = [(k, p) for k, p in msgs if (cls := type_for_key(KEYS, k)) is not None and not decodes(cls, p)]
    want = expected_rejects(KEYS, junk, 4, runner=False)
    got = {"plant/0": plant.rejects.total, "launcher/0": collector.rejects.total,
           **{f"agent/{i}": a.rejects.total for i, a in enumerate(agents)}}
    assert all(got[n] >= want[n] for n in want), (got, want)

