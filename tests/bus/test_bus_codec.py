"""bus.codec / bus.messages: round trips, rejection of bad payloads, JSON Schemas."""

from __future__ import annotations

import base64
import json
import math
import struct

import jsonschema
import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffmas.bus import codec
from diffmas.bus.codec import MessageError, decode, encode, json_schema, json_schema_bytes, type_by_name
from diffmas.bus.messages import (
    ALL_TYPES,
    AgentComm,
    AgentTick,
    Beacon,
    Command,
    CommDiag,
    CommTotals,
    Done,
    Fault,
    Hello,
    LinkCounts,
    Message,
    Notice,
    ObstacleFrame,
    ObstacleState,
    Rejected,
    RunInfo,
    RunSpec,
    Shutdown,
    Start,
    Status,
    Tick,
    Welcome,
    pack_floats,
    pack_ids,
    pack_readings,
    unpack_readings,
)
from diffmas.recorder.legacy import BodyState  # protocol version 1: still decoded from old recordings
from tests.strategies import all_finite, message_strategy

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

STRATEGIES: dict[type[Message], st.SearchStrategy] = {cls: message_strategy(cls) for cls in (*ALL_TYPES, BodyState)}

any_message = st.one_of(*(STRATEGIES[cls] for cls in ALL_TYPES))


def test_every_type_is_listed_once():
    assert len(ALL_TYPES) == len(set(ALL_TYPES))
    expected = {Start, Tick, AgentTick, Beacon, Command, Status, Done, Shutdown, LinkCounts, AgentComm, CommDiag,
                CommTotals}
    assert expected <= set(ALL_TYPES)
    assert all(issubclass(c, Message) for c in ALL_TYPES)


def test_current_field_layout():
    # The protocol: each robot's tick carries its readings, its odometry and the beacons
    # it heard, packed column-wise (the radio medium is in the plant), or, with the keyed
    # transport, names the beacons to take from Zenoh; a Beacon keeps its original seq
    # and time (so its age is known); the shared Tick (sensors, manifest) is for the
    # observers; Command reports no sends.
    assert Tick.__struct_fields__ == ("tick", "t", "live", "sensors")
    assert Beacon.__struct_fields__ == ("agent", "seq", "t", "position")
    assert AgentTick.__struct_fields__ == ("tick", "t", "agent", "position", "velocity", "sensors", "heard_from",
                                           "heard_seq", "heard_t", "heard_position", "expect", "expect_seq",
                                           "keep_from", "transmit", "obstacles")  # perceived obstacles ride along
    assert "sent" not in Command.__struct_fields__
    assert {"heard", "radius", "certified", "known", "known_seq", "cell", "samples"} <= set(Command.__struct_fields__)


@SETTINGS
@given(STRATEGIES[BodyState])
def test_state_round_trip_keeps_nested_beacons(msg):
    back = decode(BodyState, encode(msg))
    assert back == msg
    assert len(back.heard) == len(msg.heard)
    for b_back, b in zip(back.heard, msg.heard):
        assert type(b_back) is Beacon
        assert _float_bits(b_back) == _float_bits(b)
        assert all(type(v) is float for v in b_back.position)


def _float_bits(obj):
    """Every float in a nested structure, as its IEEE-754 bit pattern (sign of zero included)."""
    if isinstance(obj, msgspec.Struct):
        return _float_bits(msgspec.structs.asdict(obj))
    if isinstance(obj, float):
        return [struct.pack("<d", obj)]
    if isinstance(obj, dict):
        return [b for k in sorted(obj) for b in _float_bits(obj[k])]
    if isinstance(obj, (list, tuple)):
        return [b for x in obj for b in _float_bits(x)]
    return [repr(obj).encode()]  # ints, strs: exact repr


@SETTINGS
@given(any_message)
def test_round_trip_bit_exact(msg):
    payload = encode(msg)
    assert isinstance(payload, bytes)
    back = decode(type(msg), payload)
    assert type(back) is type(msg)
    assert back == msg
    assert _float_bits(back) == _float_bits(msg)
    # Floats stay floats (an integral float must not come back as an int).
    for name in msg.__struct_fields__:
        assert type(getattr(back, name)) is type(getattr(msg, name))


@SETTINGS
@given(any_message)
def test_encoding_is_deterministic_and_decodes_from_memoryview(msg):
    payload = encode(msg)
    assert encode(msg) == payload
    assert decode(type(msg), memoryview(payload)) == msg
    assert decode(type(msg), bytearray(payload)) == msg


def test_specific_floats_round_trip_exactly():
    for x in (-0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1 / 3, -1e-300):
        b = Beacon(agent=0, seq=0, t=abs(x), position=(x, -x))
        back = decode(Beacon, encode(b))
        assert _float_bits(back) == _float_bits(b)
        assert math.copysign(1.0, back.position[0]) == math.copysign(1.0, x)
        tk = Tick(tick=0, t=abs(x), live=(0,), sensors=pack_readings(np.array([x, -x])))
        back_t = decode(Tick, encode(tk))
        assert back_t == tk and back_t.readings().tobytes() == np.array([x, -x]).tobytes()  # every bit
        assert math.copysign(1.0, back_t.readings()[0]) == math.copysign(1.0, x)
        bs = BodyState(tick=0, t=abs(x), agent=0, position=(x, x), velocity=(-x, x), heard=(b,))  # noqa
        back_s = decode(BodyState, encode(bs))
        assert _float_bits(back_s) == _float_bits(bs)
        assert math.copysign(1.0, back_s.heard[0].position[0]) == math.copysign(1.0, x)


def test_defaults_fill_in():
    assert decode(Shutdown, b"{}") == Shutdown(reason="done")
    d = decode(Done, b'{"t":1.5,"ticks":3,"dropped":{"2":1},"rejected":0}')
    assert (d.samples, d.comm, d.reason) == (0, None, "complete")
    assert d.dropped == {"2": 1}


def test_integral_json_numbers_accepted_as_floats():
    b = decode(Beacon, b'{"agent":0,"seq":0,"t":0,"position":[1,2]}')
    assert b.position == (1.0, 2.0) and all(type(v) is float for v in b.position) and type(b.t) is float
    tk = decode(Tick, b'{"tick":0,"t":0,"live":[0],"sensors":""}')
    assert type(tk.t) is float
    bs = decode(BodyState, b'{"tick":0,"t":0,"agent":1,"position":[0,1],"velocity":[0,0],'
                           b'"heard":[{"agent":0,"seq":0,"t":0,"position":[1,2]}]}')
    assert all(type(v) is float for v in bs.heard[0].position)


def test_tick_with_no_sensors_and_state_with_no_beacons_decode():
    tk = decode(Tick, b'{"tick":5,"t":1.0,"live":[],"sensors":""}')
    assert tk == Tick(tick=5, t=1.0, live=(), sensors=b"") and tk.readings().shape == (0,)
    bs = decode(BodyState, b'{"tick":5,"t":1.0,"agent":1,"position":[0,1],"velocity":[0,0],"heard":[]}')
    assert bs.heard == ()


def test_command_cell_bits_round_trip_as_base64():
    c = Command(tick=0, t=0.0, agent=0, acceleration=(0.0, 0.0), spray=0.0, target=(0.5, 0.5), cell_size=3, heard=0,
                cell=bytes([0b10100000, 0xFF]), known=(1, 4), known_seq=(3, 2))
    wire = json.loads(encode(c))
    assert wire["cell"] == "oP8="
    assert decode(Command, encode(c)) == c


# --- bad payloads -----------------------------------------------------------------
GOOD_BEACON = {"agent": 2, "seq": 7, "t": 1.8, "position": [0.25, 0.5]}
GOOD_TICK = {"tick": 3, "t": 0.6, "live": [1, 2],
             "sensors": base64.b64encode(np.array([0.5, 0.25, 0.0, 1.5], "<f8").tobytes()).decode()}
GOOD_STATE = {
    "tick": 3, "t": 0.6, "agent": 1, "position": [0.5, 0.5], "velocity": [0.0, 0.1],
    "heard": [GOOD_BEACON, {"agent": 3, "seq": 6, "t": 1.6, "position": [0.75, 0.125]}],
}
GOOD_COMMAND = {
    "tick": 3, "t": 0.6, "agent": 1, "acceleration": [0.1, -0.2], "spray": 4.0, "target": [0.3, 0.4],
    "cell_size": 10, "heard": 2, "known": [0, 2], "known_seq": [3, 2],
}


def _with(base, **changes):
    d = dict(base)
    for k, v in changes.items():
        if v is _DROP:
            d.pop(k)
        else:
            d[k] = v
    return json.dumps(d).encode()


_DROP = object()


def _with_beacon(**changes):
    """GOOD_STATE with its first embedded beacon changed (``_DROP`` removes a field)."""
    b = dict(GOOD_BEACON)
    for k, v in changes.items():
        if v is _DROP:
            b.pop(k)
        else:
            b[k] = v
    return json.dumps(dict(GOOD_STATE, heard=[b] + GOOD_STATE["heard"][1:])).encode()


def test_good_fixtures_decode():
    decode(Beacon, json.dumps(GOOD_BEACON).encode())
    decode(Command, json.dumps(GOOD_COMMAND).encode())
    tk = decode(Tick, json.dumps(GOOD_TICK).encode())
    assert tk.live == (1, 2) and tk.readings().tolist() == [0.5, 0.25, 0.0, 1.5]
    bs = decode(BodyState, json.dumps(GOOD_STATE).encode())
    assert bs.heard[0] == Beacon(agent=2, seq=7, t=1.8, position=(0.25, 0.5))


BAD_BEACONS = [
    b"",
    b" ",
    b"null",
    b"[]",
    b"{",
    b"not json",
    b"\xff\xfe\x00garbage",
    b'"a string"',
    b"42",
    json.dumps(list(GOOD_BEACON.values())).encode(),  # array-like is not accepted
    _with(GOOD_BEACON, agent="2"),  # wrong type
    _with(GOOD_BEACON, agent=2.5),  # a fraction for an int (2.0 is the int 2, as in JSON Schema)
    _with(GOOD_BEACON, agent=True),  # bool is not an int
    _with(GOOD_BEACON, agent=None),
    _with(GOOD_BEACON, agent=1_000_001),  # out of range
    _with(GOOD_BEACON, agent=-1),
    _with(GOOD_BEACON, seq=-5),
    _with(GOOD_BEACON, seq=1.5),
    _with(GOOD_BEACON, position=[0.1]),  # wrong arity
    _with(GOOD_BEACON, position=[0.1, 0.2, 0.3]),
    _with(GOOD_BEACON, position=["0.1", 0.2]),
    _with(GOOD_BEACON, position={"x": 0.1, "y": 0.2}),
    _with(GOOD_BEACON, position=None),
    _with(GOOD_BEACON, extra=1),  # unknown field
    _with(GOOD_BEACON, tick=3),  # the old layout's fields are unknown now
    _with(GOOD_BEACON, t=-0.6),  # negative time
    _with(GOOD_BEACON, t="0.6"),
    _with(GOOD_BEACON, agent=_DROP),  # missing field
    _with(GOOD_BEACON, seq=_DROP),
    _with(GOOD_BEACON, t=_DROP),
    _with(GOOD_BEACON, position=_DROP),
    b'{"agent":2,"seq":7,"t":0,"position":[NaN,0.5]}',
    b'{"agent":2,"seq":7,"t":0,"position":[0.25,Infinity]}',
    b'{"agent":2,"seq":7,"t":0,"position":[-Infinity,0.5]}',
    b'{"agent":2,"seq":7,"t":0,"position":[nan,0.5]}',
    b'{"agent":2,"seq":7,"t":0,"position":[1e400,0.5]}',  # overflows to inf
    b'{"agent":2,"seq":7,"t":NaN,"position":[0.25,0.5]}',
    b'{"agent":2,"seq":7,"t":0,"position":[0.25,0.5]} trailing',
    b'{"agent":2,"seq":7,"t":0,"position":[0.25,0.5]}{}',
    b"{'agent':2}",  # not JSON quoting
]


@pytest.mark.parametrize("payload", BAD_BEACONS)
def test_bad_beacon_payload_raises_message_error(payload):
    with pytest.raises(MessageError):
        decode(Beacon, payload)


BAD_TICKS = [
    b"",
    b"null",
    b"[]",
    b"{}",
    json.dumps(list(GOOD_TICK.values())).encode(),  # array-like is not accepted
    _with(GOOD_TICK, tick=-1),  # negative tick
    _with(GOOD_TICK, tick="3"),  # wrong type
    _with(GOOD_TICK, tick=3.5),  # a fraction for an int (3.0 is the int 3)
    _with(GOOD_TICK, tick=True),  # bool is not an int
    _with(GOOD_TICK, tick=None),
    _with(GOOD_TICK, t=-0.1),  # negative time
    _with(GOOD_TICK, t="0.6"),
    _with(GOOD_TICK, live=[-1]),
    _with(GOOD_TICK, live=[1_000_001]),
    _with(GOOD_TICK, live=[1.5]),
    _with(GOOD_TICK, live=None),
    _with(GOOD_TICK, sensors=["0.5"]),
    _with(GOOD_TICK, sensors=[0.5, 0.25]),  # the readings travel packed, not as numbers
    _with(GOOD_TICK, sensors="not base64!"),
    _with(GOOD_TICK, sensors=[[0.5]]),
    _with(GOOD_TICK, sensors=None),
    _with(GOOD_TICK, beacons=[]),  # the beacons left the tick: an unknown field now
    _with(GOOD_TICK, extra=1),  # unknown field
    _with(GOOD_TICK, values=[0.5]),  # the old Sensors field name
    _with(GOOD_TICK, tick=_DROP),  # missing fields
    _with(GOOD_TICK, t=_DROP),
    _with(GOOD_TICK, live=_DROP),
    _with(GOOD_TICK, sensors=_DROP),
    b'{"tick":3,"t":NaN,"live":[],"sensors":[]}',
    b'{"tick":3,"t":Infinity,"live":[],"sensors":[]}',
    b'{"tick":3,"t":0.6,"live":[],"sensors":[NaN]}',
    b'{"tick":3,"t":0.6,"live":[],"sensors":[1e400]}',  # overflows to inf
    b'{"tick":3,"t":0.6,"live":[],"sensors":[0.5]',  # truncated
    b'{"tick":3,"t":0.6,"live":[],"sensors":[]} trailing',
    b'{"tick":0,"t":0,"live":[],"values":[]}',  # a whole old-style Sensors payload
]

BAD_STATES = [
    _with(GOOD_STATE, heard=None),
    _with(GOOD_STATE, heard={}),
    _with(GOOD_STATE, heard=GOOD_BEACON),  # one beacon, not a list of them
    _with(GOOD_STATE, heard=[None]),
    _with(GOOD_STATE, heard=[[2, 7, 1.8, [0.25, 0.5]]]),  # array-like beacon
    _with(GOOD_STATE, heard=[1.5]),
    _with(GOOD_STATE, agent=-1),
    _with(GOOD_STATE, velocity=[0.0]),
    _with(GOOD_STATE, extra=1),
    # A bad beacon nested inside an otherwise good state.
    _with_beacon(agent=-1),
    _with_beacon(agent=1_000_001),
    _with_beacon(agent="2"),
    _with_beacon(agent=True),
    _with_beacon(seq=-1),
    _with_beacon(seq=0.5),
    _with_beacon(t=-1.0),
    _with_beacon(position=[0.1]),
    _with_beacon(position=[0.1, 0.2, 0.3]),
    _with_beacon(position=["a", 0.2]),
    _with_beacon(position=None),
    _with_beacon(extra=1),
    _with_beacon(tick=3),  # old-layout beacon
    _with_beacon(agent=_DROP),
    _with_beacon(seq=_DROP),
    _with_beacon(t=_DROP),
    _with_beacon(position=_DROP),
    b'{"tick":3,"t":0.6,"agent":1,"position":[0,0],"velocity":[0,0],"heard":[{"agent":0,"seq":0,"t":0,"position":[NaN,0]}]}',
    b'{"tick":3,"t":0.6,"agent":1,"position":[0,0],"velocity":[0,0],"heard":[{"agent":0,"seq":0,"t":0,"position":[0,-Infinity]}]}',
    b'{"tick":3,"t":0.6,"agent":1,"position":[0,0],"velocity":[0,0],"heard":[{"agent":0,"seq":0,"t":0,"position":[1e400,0]}]}',
    # truncated
    b'{"tick":3,"t":0.6,"agent":1,"position":[0,0],"velocity":[0,0],"heard":[{"agent":0,"seq":0,"t":0,"position":[0,0]}',
]


@pytest.mark.parametrize("payload", BAD_STATES)
def test_bad_state_payload_raises_message_error(payload):
    with pytest.raises(MessageError):
        decode(BodyState, payload)


@pytest.mark.parametrize("payload", BAD_TICKS)
def test_bad_tick_payload_raises_message_error(payload):
    with pytest.raises(MessageError):
        decode(Tick, payload)


@pytest.mark.parametrize(
    "payload",
    [
        _with(GOOD_COMMAND, spray=-1.0),
        _with(GOOD_COMMAND, cell_size=-1),
        _with(GOOD_COMMAND, heard=1.5),
        _with(GOOD_COMMAND, heard=-1),
        _with(GOOD_COMMAND, acceleration=[0.0, "x"]),
        _with(GOOD_COMMAND, tick=_DROP),  # the mandatory fields (the diagnostics have defaults)
        _with(GOOD_COMMAND, acceleration=_DROP),
        _with(GOOD_COMMAND, spray=_DROP),
        _with(GOOD_COMMAND, sent=1),  # removed field: now unknown
        _with(GOOD_COMMAND, target=[0.1, 0.2, 0.3]),
        _with(GOOD_COMMAND, radius=-0.1),
        _with(GOOD_COMMAND, certified=1),
        _with(GOOD_COMMAND, known=[-1]),
        _with(GOOD_COMMAND, known_seq=[-1]),
        _with(GOOD_COMMAND, cell="not base64!"),
        _with(GOOD_COMMAND, samples=-1),
    ],
)
def test_bad_command_payload_raises_message_error(payload):
    with pytest.raises(MessageError):
        decode(Command, payload)


@pytest.mark.parametrize(
    "cls,payload",
    [
        (Shutdown, b'{"reason":"\\ud800"}'),  # lone surrogate escape
        (Shutdown, b'{"reason":"a\x00b"}'),  # raw control character
        (Shutdown, b'{"reason":"\xff"}'),  # invalid UTF-8
        (Shutdown, b'{"reason":5}'),
        (Status, b'{"positions":' + b"[" * 100_000),  # deep nesting
        (Done, b'{"dropped":' + b'{"a":' * 5000),
        (Done, b'{"t":0,"ticks":1' + b"0" * 5000 + b',"dropped":{},"rejected":0}'),  # huge int
        (Done, b'{"t":0,"ticks":1,"dropped":{"1":"x"},"rejected":0}'),
        (Done, b'{"t":0,"ticks":1,"dropped":[],"rejected":0}'),
        (Start, b'{"expect":[],"wall_time":1' + b"0" * 5000 + b"}"),  # overflows to inf
        (Start, b'{"expect":[1],"wall_time":0}'),
        (Tick, b'{"tick":0,"t":0,"live":[-1],"sensors":[]}'),
        (Tick, b'{"tick":0,"t":0,"live":[],"sensors":[NaN]}'),
        (Tick, b'{"tick":0,"t":0,"live":[],"sensors":' + b"[" * 100_000),  # deep nesting
        (BodyState, b'{"tick":0,"t":0,"agent":0,"position":[0,0],"velocity":[0,0],"heard":' + b"[" * 100_000),
        (BodyState, b'{"tick":0,"t":0,"agent":0,"position":[0,0],"velocity":[0,0],"heard":[{"agent":1'
                    + b"0" * 5000 + b',"seq":0,"t":0,"position":[0,0]}]}'),  # huge int
        (Done, b'{"t":0,"ticks":1,"dropped":{},"rejected":0,"comm":{"transmitted":-1}}'),
        (CommDiag, b'{"tick":0,"t":0,"transmitted":0,"offered":0,"delivered":0,"dropped":0,"in_flight":0,'
                   b'"links":{"src":[-1]},"agents":[]}'),
        (Status, b'{"tick":0,"t":[],"P":[],"traj_t":[],"positions":[[[0.1]]],"sprayed":0,"overdose":0}'),
    ],
)
def test_other_bad_payloads_raise_message_error(cls, payload):
    with pytest.raises(MessageError):
        decode(cls, payload)


def test_message_error_is_a_value_error_and_names_the_type():
    with pytest.raises(ValueError, match="Beacon"):
        decode(Beacon, b"")


@SETTINGS
@given(any_message)
def test_every_strict_prefix_is_rejected(msg):
    payload = encode(msg)
    # Every strict prefix of a JSON object is incomplete JSON.
    cuts = sorted({0, 1, len(payload) // 2, len(payload) - 1} | set(range(0, len(payload), max(1, len(payload) // 7))))
    for n in cuts:
        if n < len(payload):
            with pytest.raises(MessageError):
                decode(type(msg), payload[:n])


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_unknown_field_rejected_for_every_type(cls):
    base = json.loads(encode(_minimal(cls)))
    base["zzz_unknown"] = 0
    with pytest.raises(MessageError):
        decode(cls, json.dumps(base).encode())


def _minimal(cls):
    return {
        Start: Start(expect=("a",), wall_time=1.0),
        Tick: Tick(tick=0, t=0.0, live=(0,), sensors=pack_readings(np.array([0.5]))),
        BodyState: BodyState(tick=0, t=0.0, agent=0, position=(0.5, 0.5), velocity=(0.0, 0.0),
                             heard=(Beacon(agent=1, seq=0, t=0.0, position=(0.5, 0.5)),)),
        AgentTick: _agent_tick(),
        Beacon: Beacon(agent=0, seq=0, t=0.0, position=(0.5, 0.5)),
        Command: Command(tick=0, t=0.0, agent=0, acceleration=(0.0, 0.0), spray=0.0, target=(0.5, 0.5), cell_size=0, heard=0,
                         known=(1,), known_seq=(0,), cell=b"\x80"),
        Status: Status(tick=0, t=(0.0,), P=(0.0,), traj_t=(0.0,), positions=(((0.5, 0.5),),), sprayed=0.0, overdose=0.0),
        Done: Done(t=0.0, ticks=0, dropped={}, rejected=0, comm=CommTotals(transmitted=1)),
        Shutdown: Shutdown(),
        LinkCounts: LinkCounts(src=(0,), dst=(1,), offered=(1,), delivered=(1,), dropped=(0,)),
        AgentComm: AgentComm(agent=0, heard=1, neighbours=(1,), ages=(0.2,), radius=0.3, certified=True,
                             cell_error=0.0),
        CommDiag: CommDiag(tick=0, t=0.0, transmitted=1, offered=1, delivered=1, dropped=0, in_flight=0,
                           links=LinkCounts(src=(), dst=(), offered=(), delivered=(), dropped=()), agents=()),
        CommTotals: CommTotals(),
        Rejected: Rejected(node="agent/3", total=2, by_kind={"clock/tick": 2}),
        ObstacleState: ObstacleState(id=0, kind="circle", center=(0.5, 0.5), radius=0.1),
        ObstacleFrame: ObstacleFrame(tick=0, t=0.0, obstacles=(ObstacleState(
            id=1, kind="polygon", center=(0.0, 0.0), vertices=((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))),)),
        RunSpec: RunSpec(t=0.0, scenario={"name": "x", "plant": {"dt": 0.002}}, seed=1),
        Hello: Hello(agent=1, protocol=1, name="x"),
        Welcome: Welcome(agent=1, protocol=1, accepted=True, scenario={"name": "x"}),
        Fault: Fault(agent=1, tick=2, t=0.4, error="controller raised"),
        Notice: Notice(agent=1, tick=2, t=0.4, kind="refused", reason="t 0.5 is not the tick's time 0.4"),
        RunInfo: RunInfo(agent_processes=1, wall={"startup": 0.5, "sim": 1.25, "total": 2.0}, agent_pids={"0": 4321}),
    }[cls]


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(ALL_TYPES), st.binary(max_size=200))
def test_fuzz_arbitrary_bytes_only_message_error(cls, payload):
    try:
        out = decode(cls, payload)
    except MessageError:
        return
    assert isinstance(out, cls)
    assert all_finite(out)


@settings(max_examples=150, deadline=None)
@given(any_message, st.data())
def test_fuzz_mutated_encodings_only_message_error(msg, data):
    """Byte-level mutations of valid encodings reach the validation paths."""
    payload = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "insert", "delete"]))
        pos = data.draw(st.integers(0, max(0, len(payload) - 1)))
        if op == "flip" and payload:
            payload[pos] = data.draw(st.sampled_from(b'0123456789-+.eE"{}[],:ntfuaNI \xff'))
        elif op == "insert":
            payload[pos:pos] = data.draw(st.sampled_from([b"-", b"NaN", b"Infinity", b"1e999", b'"', b",", b"null", b"true"]))
        elif payload:
            del payload[pos]
    try:
        out = decode(type(msg), bytes(payload))
    except MessageError:
        return
    assert isinstance(out, type(msg))
    assert all_finite(out)


# --- JSON Schemas -----------------------------------------------------------------
@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_schema_is_valid_and_self_contained(cls):
    schema = json_schema(cls)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["title"] == f"diffmas.{cls.__name__}"
    assert schema["type"] == "object"
    assert "$ref" not in schema
    assert set(schema["properties"]) == set(cls.__struct_fields__)
    assert schema.get("additionalProperties") is False
    assert json.loads(json_schema_bytes(cls)) == schema
    # No dangling references anywhere.
    text_ = json.dumps(schema)
    for ref in [p.split('"')[0] for p in text_.split('"$ref": "')[1:]]:
        assert ref.startswith("#/$defs/") and ref.rsplit("/", 1)[-1] in schema.get("$defs", {})


@SETTINGS
@given(any_message)
def test_encoded_messages_validate_against_their_schema(msg):
    validator = jsonschema.Draft202012Validator(json_schema(type(msg)))
    validator.validate(json.loads(encode(msg)))


# 1.0 is an integer to JSON Schema and to the decoder alike (tests/bus/test_bus_schemas.py).
WRONG_VALUES = ["x", None, [], {}, True, -1, -0.5, 1.0, 2.5, [1.5], [1.5, 2.5], [1.5, 2.5, 3.5], ["a", "b"]]


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_schema_and_decoder_agree_on_wrong_typed_fields(cls):
    """Replace one field by a wrong-typed value: the schema rejects iff the decoder does."""
    base = json.loads(encode(_minimal(cls)))
    validator = jsonschema.Draft202012Validator(json_schema(cls))
    rejected_any = False
    props = json_schema(cls)["properties"]
    for field in base:
        for bad in WRONG_VALUES:
            if isinstance(bad, str) and "contentEncoding" in props[field]:
                continue  # JSON Schema's contentEncoding annotates; it does not check base64
            obj = dict(base, **{field: bad})
            schema_ok = validator.is_valid(obj)
            try:
                decode(cls, json.dumps(obj).encode())
                decoder_ok = True
            except MessageError:
                decoder_ok = False
            assert schema_ok == decoder_ok, (field, bad, schema_ok, decoder_ok)
            rejected_any |= not schema_ok
    if base:
        assert rejected_any
    # An unknown field and a wrong top-level type fail the schema too.
    assert not validator.is_valid(dict(base, zzz_unknown=1))
    assert not validator.is_valid([])


def test_schema_and_decoder_agree_on_wrong_typed_nested_beacon_fields():
    """The same agreement one level down: a wrong-typed field of a Beacon inside a BodyState."""
    base = json.loads(encode(_minimal(BodyState)))
    validator = jsonschema.Draft202012Validator(json_schema(BodyState))
    assert validator.is_valid(base)
    inner = base["heard"][0]
    rejected_any = False
    for field in inner:
        for bad in WRONG_VALUES:
            obj = dict(base, heard=[dict(inner, **{field: bad})])
            schema_ok = validator.is_valid(obj)
            try:
                decode(BodyState, json.dumps(obj).encode())
                decoder_ok = True
            except MessageError:
                decoder_ok = False
            assert schema_ok == decoder_ok, (field, bad, schema_ok, decoder_ok)
            rejected_any |= not schema_ok
    assert rejected_any
    assert not validator.is_valid(dict(base, heard=[dict(inner, zzz_unknown=1)]))
    assert not validator.is_valid(dict(base, heard=[{k: v for k, v in inner.items() if k != "seq"}]))


def test_state_schema_defines_the_nested_beacon():
    schema = json_schema(BodyState)
    assert "Beacon" in schema.get("$defs", {})
    beacon_def = schema["$defs"]["Beacon"]
    assert set(beacon_def["properties"]) == set(Beacon.__struct_fields__)
    assert beacon_def.get("additionalProperties") is False
    assert schema["properties"]["heard"]["items"] == {"$ref": "#/$defs/Beacon"}


def test_wrong_typed_beacon_fails_schema():
    validator = jsonschema.Draft202012Validator(json_schema(Beacon))
    assert validator.is_valid(GOOD_BEACON)
    for bad in (dict(GOOD_BEACON, agent="3"), dict(GOOD_BEACON, agent=-1), dict(GOOD_BEACON, position=[1.0]),
                dict(GOOD_BEACON, tick=3), {k: v for k, v in GOOD_BEACON.items() if k != "seq"}):
        assert not validator.is_valid(bad)


def test_wrong_typed_tick_fails_schema():
    validator = jsonschema.Draft202012Validator(json_schema(Tick))
    assert validator.is_valid(GOOD_TICK)
    bad_ticks = [
        dict(GOOD_TICK, tick="3"),
        dict(GOOD_TICK, tick=-1),
        dict(GOOD_TICK, t=-0.1),
        dict(GOOD_TICK, live=[-1]),
        dict(GOOD_TICK, sensors=["x"]),
        dict(GOOD_TICK, beacons=[]),
        dict(GOOD_TICK, values=[0.5]),
        {k: v for k, v in GOOD_TICK.items() if k != "sensors"},
    ]
    for bad in bad_ticks:
        assert not validator.is_valid(bad), bad
        with pytest.raises(MessageError):
            decode(Tick, json.dumps(bad).encode())


def test_wrong_typed_state_fails_schema():
    """Schema validation reaches into the beacons embedded in a body state."""
    validator = jsonschema.Draft202012Validator(json_schema(BodyState))
    assert validator.is_valid(GOOD_STATE)
    bad_states = [dict(GOOD_STATE, heard=[None]), dict(GOOD_STATE, heard=GOOD_BEACON), dict(GOOD_STATE, agent=-1),
                  {k: v for k, v in GOOD_STATE.items() if k != "heard"}]
    for changes in ({"agent": "2"}, {"agent": -1}, {"agent": 1_000_001}, {"seq": -1}, {"t": -1.0},
                    {"position": [1.0]}, {"position": ["a", "b"]}, {"tick": 3}, {"extra": 1}):
        bad_states.append(json.loads(_with_beacon(**changes)))
    for missing in ("agent", "seq", "t", "position"):
        bad_states.append(json.loads(_with_beacon(**{missing: _DROP})))
    for bad in bad_states:
        assert not validator.is_valid(bad), bad
        with pytest.raises(MessageError):
            decode(BodyState, json.dumps(bad).encode())


def test_type_by_name():
    for cls in ALL_TYPES:
        assert type_by_name(cls.__name__) is cls
    with pytest.raises(KeyError):
        type_by_name("Nope")


@given(st.lists(st.tuples(st.integers(0, 1_000_000), st.integers(0, 2**32 - 1),
                          st.floats(0, 1e300, allow_nan=False), st.floats(allow_nan=False, allow_infinity=False),
                          st.floats(allow_nan=False, allow_infinity=False)), max_size=20))
def test_agent_tick_beacon_columns_round_trip_every_bit(rows: list) -> None:
    """Packed beacons come back as the same numbers, bit for bit, in order."""
    a = np.array([r[0] for r in rows], dtype=np.int64)
    q = np.array([r[1] for r in rows], dtype=np.int64)
    t = np.array([r[2] for r in rows], dtype=float)
    p = np.array([r[3:] for r in rows], dtype=float).reshape(-1, 2)
    msg = AgentTick(tick=3, t=0.6, agent=1, position=(0.5, 0.25), velocity=(-0.1, 0.0), sensors=b"",
                    heard_from=pack_ids(a), heard_seq=pack_ids(q), heard_t=pack_floats(t), heard_position=pack_floats(p))
    back = decode(AgentTick, encode(msg)).heard()
    assert back.agent.tolist() == a.tolist() and back.seq.tolist() == q.tolist() and len(back) == len(rows)
    assert back.t.tobytes() == t.tobytes() and back.position.tobytes() == p.tobytes()
    schema = jsonschema.Draft202012Validator(json_schema(AgentTick))
    assert schema.is_valid(json.loads(encode(msg)))


def _agent_tick(**columns: bytes) -> AgentTick:
    good = {"heard_from": pack_ids(np.array([2, 7])), "heard_seq": pack_ids(np.array([3, 3])),
            "heard_t": pack_floats(np.array([0.6, 0.6])), "heard_position": pack_floats(np.array([[0.1, 0.2], [0.3, 0.4]]))}
    return AgentTick(tick=3, t=0.6, agent=1, position=(0.5, 0.25), velocity=(0.0, 0.0),
                     sensors=pack_readings(np.array([0.5])), **dict(good, **columns))


@pytest.mark.parametrize("columns, why", [
    ({"heard_from": pack_ids(np.array([2]))}, "different lengths"),
    ({"heard_position": pack_floats(np.array([[0.1, 0.2]]))}, "different lengths"),
    ({"heard_t": pack_floats(np.array([0.6]))}, "different lengths"),
    ({"heard_from": pack_ids(np.array([2, 7]))[:7]}, "7 bytes"),
    ({"heard_seq": b"\x00" * 9}, "9 bytes"),
    ({"heard_t": b"\x00" * 12}, "12 bytes"),
    ({"heard_position": pack_floats(np.array([0.1, 0.2, 0.3]))}, "24 bytes"),
    ({"heard_t": pack_floats(np.array([0.6, np.nan]))}, "NaN or infinite"),
    ({"heard_position": pack_floats(np.array([[0.1, np.inf], [0.3, 0.4]]))}, "NaN or infinite"),
    ({"heard_position": pack_floats(np.array([[0.1, 0.2], [-np.inf, 0.4]]))}, "NaN or infinite"),
    ({"heard_from": pack_ids(np.array([2, 1_000_001]))}, "robot id 1000001"),  # what no AgentId allows
])
def test_agent_tick_beacons_refuse_what_is_not_whole_finite_columns(columns, why):
    msg = decode(AgentTick, encode(_agent_tick(**columns)))  # the JSON is well-formed: the columns are checked apart
    with pytest.raises(ValueError, match=why):
        msg.heard()


def test_agent_tick_expected_beacons_refuse_columns_that_disagree():
    msg = _agent_tick()
    assert [c.tolist() for c in msg.expected()] == [[], []]
    named = msgspec.structs.replace(msg, expect=pack_ids(np.array([4, 5])), expect_seq=pack_ids(np.array([2, 3])))
    assert [c.tolist() for c in named.expected()] == [[4, 5], [2, 3]]
    for bad in ({"expect": pack_ids(np.array([4]))}, {"expect_seq": b"\x01\x02"},
                {"expect": pack_ids(np.array([4, 2**32 - 1]))}):
        with pytest.raises(ValueError):
            msgspec.structs.replace(named, **bad).expected()
    assert _agent_tick().heard().agent.tolist() == [2, 7]
    with pytest.raises(ValueError, match="NaN or infinite"):
        msgspec.structs.replace(msg, sensors=pack_readings(np.array([np.nan]))).readings()


def test_packed_readings_round_trip_and_refuse_what_is_not_readings():
    values = np.array([0.0, -0.0, 5e-324, 1.7976931348623157e308, 1 / 3])
    packed = pack_readings(values)
    assert len(packed) == 8 * len(values) and unpack_readings(packed).tobytes() == values.tobytes()
    tk = decode(Tick, encode(Tick(tick=1, t=0.2, live=(0,), sensors=packed)))
    assert tk.readings().tobytes() == values.tobytes()
    with pytest.raises(ValueError, match="9 bytes"):
        unpack_readings(packed[:9])
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="NaN or infinite"):
            Tick(tick=1, t=0.2, live=(0,), sensors=pack_readings(np.array([0.5, bad]))).readings()


@given(st.binary(max_size=3000), st.integers(0, 1_000_000))
def test_a_field_encoded_once_is_the_field_encoded(sensors: bytes, agent: int) -> None:
    """The plant base64s the tick's readings once for every robot's AgentTick: same bytes."""
    whole = AgentTick(tick=3, t=0.6, agent=agent, position=(0.5, 0.25), velocity=(-0.1, 0.0), sensors=sensors,
                      heard_from=pack_ids(np.array([agent])))
    spliced = msgspec.structs.replace(whole, sensors=codec.encoded_once(sensors))  # type: ignore[arg-type]
    assert codec.encode(spliced) == codec.encode(whole)
    assert codec.decode(AgentTick, codec.encode(spliced)) == whole
