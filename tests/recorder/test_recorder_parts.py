"""Pure parts of the recorder: simulated-time stamps, sequence gaps, Foxglove geometry."""

from __future__ import annotations

import json

import jsonschema
import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.bus.codec import encode
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick, Beacon, Command, Done, Status, Tick, pack_floats, pack_ids, pack_readings
from diffmas.recorder.foxglove import VIEWS, FoxgloveViews, coverage_cost, grid_message
from diffmas.recorder.gaps import SeqTracker
from diffmas.recorder.legacy import BodyState
from diffmas.recorder.stamps import Stamper


def test_stamps_scalar_list_tick_and_latest():
    s = Stamper()
    assert s.sim_time(b'{"tick":3,"t":0.6,"live":[0,1],"sensors":[1.0]}') == 0.6
    assert s.sim_time(b'{"tick":3,"agent":1,"acceleration":[0.0,0.0]}') == 0.6  # tick -> time
    assert s.sim_time(b'{"tick":3,"t":[0.602,0.604,0.8],"P":[1,2,3]}') == 0.8  # last of a list
    assert s.sim_time(b'{"expect":["agent/0"],"wall_time":12.5}') == 0.8  # latest known
    assert s.sim_time(b'{"tick":9,"agent":0}') == 0.8  # unknown tick
    assert s.sim_time(b"not json") == 0.8
    assert s.stamp(b'{"t":5.0,"ticks":23}') == 5_000_000_000
    assert Stamper().sim_time(b'{"tick":0,"t":[],"P":[]}') == 0.0


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10**9), st.floats(0.0, 1e10, allow_nan=False))
def test_stamps_read_every_encoded_time_exactly(tick, t):
    """The fast path reads what msgspec wrote (every float repr: 1e-05, 12.0, 3e+20 ...)."""
    msgs = [Tick(tick=tick, t=t, live=(0,), sensors=pack_readings(np.array([1.5]))),
            Command(tick=tick, t=t, agent=0, acceleration=(0.0, 0.0), spray=0.0, target=(0.5, 0.5), cell_size=0,
                    heard=0, known=(), known_seq=()),
            Done(t=t, ticks=1, dropped={}, rejected=0)]
    for m in msgs:
        s = Stamper()
        assert s.sim_time(encode(m)) == t and s.stamp(encode(m)) == round(t * 1e9)
    assert s.ticks == {} and Stamper().sim_time(b'{"t":1e400,"n":1}') == 0.0  # out of range: not a time


def test_seq_tracker_counts_holes_reorders_and_late_start():
    tr = SeqTracker()
    for seq in (0, 1, 2, 5, 6, 4):
        tr.update("k/a", (7, seq))
    for seq in (10, 11):
        tr.update("k/b", (8, seq))
    tr.update("k/c", None)
    s = tr.summary()
    assert s["gaps"] == 2 and s["out_of_order"] == 1 and s["missed_before_start"] == 10 and s["unnumbered"] == 1
    assert [p["received"] for p in s["publishers"]] == [6, 2]


def test_grid_orientation_one_cell_per_node():
    m = 4
    values = np.arange(m * m, dtype=float)  # entry i*m + j is the sensor at ((i+1)h, (j+1)h)
    g = grid_message(1.5, values, m)
    data = np.frombuffer(__import__("base64").b64decode(g["data"]), dtype="<f4").reshape(m, m)
    i, j = 1, 3
    assert data[j, i] == values[i * m + j]  # row = y index, column = x index
    h = 1 / (m + 1)
    assert g["pose"]["position"]["x"] == pytest.approx(h / 2) and g["cell_size"] == {"x": h, "y": h}
    assert g["row_stride"] == 4 * m and g["cell_stride"] == 4 and g["column_count"] == m
    assert g["timestamp"] == {"sec": 1, "nsec": 500_000_000}


def test_coverage_cost_matches_brute_force():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 1, size=(50, 2))
    w = rng.uniform(-0.2, 1, size=50)
    robots = rng.uniform(0, 1, size=(4, 2))
    ref = 0.0
    for j in range(50):
        d = [((xy[j] - r) ** 2).sum() for r in robots]
        ref += max(w[j], 0) * min(d)
    assert coverage_cost(xy, w, robots) == pytest.approx(ref)


def _agent_tick_1(keys: Keys, legacy: bool) -> tuple[str, bytes]:
    """Robot 1's tick 0, hearing robot 0 at (0.3, 0.3): as this version sends it, or as
    protocol version 1 did (a BodyState, read from old recordings)."""
    if legacy:
        return keys.state_v1(1), encode(BodyState(tick=0, t=0.4, agent=1, position=(0.6, 0.7), velocity=(0.0, 0.0),
                                                  heard=(Beacon(agent=0, seq=0, t=0.4, position=(0.3, 0.3)),)))
    return keys.agent_tick(1), encode(AgentTick(
        tick=0, t=0.4, agent=1, position=(0.6, 0.7), velocity=(0.0, 0.0), sensors=pack_readings(np.full(25, 0.1)),
        heard_from=pack_ids(np.array([0])), heard_seq=pack_ids(np.array([0])), heard_t=pack_floats(np.array([0.4])),
        heard_position=pack_floats(np.array([[0.3, 0.3]]))))


@pytest.mark.parametrize("legacy", [False, True], ids=["agent-tick", "v1-state"])
def test_views_validate_against_their_schemas(legacy):
    keys = Keys("v")
    v = FoxgloveViews(keys, {"plant": {"sources": [{"position": [0.75, 0.35]}]}})
    m = 5
    tick = Tick(tick=0, t=0.4, live=(0, 1), sensors=pack_readings(np.full(m * m, 0.1)))
    status = Status(tick=0, t=(0.398, 0.4), P=(1.0, 1.1), traj_t=(0.4,), positions=(((0.3, 0.3), (0.6, 0.7)),),
                    sprayed=0.0, overdose=0.0)
    assert v.wants(_agent_tick_1(keys, legacy)[0])
    assert v.feed(*_agent_tick_1(keys, legacy), 1) == []
    out = v.feed(keys.status, encode(status), 1)
    out += v.feed(keys.tick, encode(tick), 2)
    for a in (0, 1):
        cmd = Command(tick=0, t=0.4, agent=a, acceleration=(0.0, 0.0), spray=1.0 + a, target=(0.5, 0.5), cell_size=3,
                      heard=1, known=(1 - a,), known_seq=(0,), cell=b"\x01\x02\x03\x04")
        out += v.feed(keys.cmd(a), encode(cmd), 3)
    out += v.feed(keys.status, encode(msgspec.structs.replace(
        status, t=(0.402,), P=(1.2,), traj_t=(0.41,), positions=(((0.31, 0.3), (0.6, 0.69)),))), 4)
    topics = {o[0] for o in out}
    assert topics == set(VIEWS)
    for topic, payload, _, _ in out:
        jsonschema.validate(json.loads(payload), VIEWS[topic][1])
    assert v.errors == 0
    sprays = [json.loads(p) for t, p, _, _ in out if t == "foxglove/sprays"]
    assert sprays == [{"t": 0.4, "tick": 0, "spray": [1.0, 2.0], "total": 3.0}]
    assert v.feed(keys.tick, b"garbage", 5) == [] and v.errors == 1
    scene = json.loads(next(p for t, p, _, _ in out if t == "foxglove/scene"))
    links = next(e for e in scene["entities"] if e["id"] == "links")
    assert [(q["x"], q["y"]) for q in links["lines"][0]["points"]] == [(0.3, 0.3), (0.6, 0.7)]
