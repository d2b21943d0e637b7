"""recorder.legacy: a recording made before the radio counters' renames still analyses.

``data/lossy-2x2-62eb73b.mcap`` was recorded at commit 62eb73b (the counters still named
``sent``/``owed``, Done repeating them): ``scenarios/comm/lossy-4x4.toml`` with
``duration=1.2``, ``agents.grid=2``, ``plant.intervals=10``, run in process
(``diffmas.runs.inprocess.run_inprocess``, run id "old") into a ``RecorderNode`` with
``views=False`` and a RunInfo of one agent process and wall {startup 0.5, sim 1.25,
total 1.75}.  The run is deterministic, so this version running the same scenario must
give what ``diffmas analyze`` reads from the old file, every key of metrics.json.  The file
was recorded on another machine: its floats compare to ``tolerance.CROSS_MACHINE_RTOL``
(their last bits differ from this machine's run); counts, keys and names exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import CommDiag, CommTotals, Done, LinkCounts, Rejected, Status
from diffmas.cli.main import main as cli
from diffmas.recorder.commdiag import comm_report, recorded_comm
from diffmas.recorder.legacy import upgrade
from diffmas.recorder.reader import open_recording
from diffmas.report.analysis import analyze
from diffmas.report.metrics import metrics_json
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import ROOT
from tests.tolerance import assert_close

OLD = Path(__file__).parent / "data" / "lossy-2x2-62eb73b.mcap"
SETS = ["duration=1.2", "agents.grid=2", "plant.intervals=10"]
WALL = {"startup": 0.5, "sim": 1.25, "total": 1.75}


def _payloads(topic_of) -> list[bytes]:
    rec = open_recording(OLD)
    return [m.data for _ch, m in rec.messages({topic_of(rec.keys)})]


@pytest.fixture(scope="module")
def fresh() -> tuple[dict, list[CommDiag]]:
    """This version's run of the recorded scenario: its metrics and its diag/comm messages."""
    s = load_scenario(ROOT / "scenarios" / "comm" / "lossy-4x4.toml", SETS)
    diags: list[CommDiag] = []
    res = run_inprocess(assemble(s), "old",
                        taps=((Keys("old").diag_comm, lambda k, p: diags.append(codec.decode(CommDiag, p))),))
    m = metrics_json(res, s, agent_processes=1, wall=WALL)
    return m, diags


def test_the_fixture_is_in_the_old_names():
    (done,) = _payloads(lambda k: k.done)
    assert b'"owed"' in done and b'"sent_by"' in done and b'"samples_sent"' in done
    assert all(b'"sent"' in p for p in _payloads(lambda k: k.diag_comm))
    assert all(b'"sent"' in p for p in _payloads(lambda k: k.status))
    with pytest.raises(codec.MessageError):
        codec.decode(Done, done)  # what the upgrade is for


def test_analyze_of_the_old_recording_equals_this_versions_run(fresh):
    got, _s = analyze(OLD)
    assert got.pop("complete") is True
    want = fresh[0]
    # The scenario as that version resolved it (its schema may grow keys later): settings
    # read from the same file, not computed, so exact.
    assert got.pop("resolved_scenario")["comm"]["loss"] == want.pop("resolved_scenario")["comm"]["loss"]
    assert_close(got, want, "diffmas analyze of the old recording against this version's run")
    c = got["comm"]
    assert c["transmitted"] == c["sent"] == 4 * 4 and c["offered"] == 4 * 3 * 4
    assert c["offered"] == c["delivered"] + c["dropped"] + c["in_flight"] and c["dropped"] > 0
    assert c["samples"]["offered"] == c["samples"]["sent"] == 81 * 4 * 4


def test_the_old_recordings_radio_report_equals_this_versions(fresh, tmp_path):
    old = recorded_comm(open_recording(OLD), 4)
    assert old is not None
    assert_close(old.to_json(), comm_report(fresh[1], 4).to_json(), "the old recording's comm.json")
    assert old.totals == {k: fresh[0]["comm"][k] for k in ("offered", "delivered", "dropped")}
    out = tmp_path / "an"
    assert cli(["analyze", str(OLD), "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert json.loads((out / "metrics.json").read_text())["comm"]["transmitted"] == 16
    assert (out / "comm.json").exists()


def test_upgrade_renames_each_old_field_and_decodes():
    st = upgrade(Status, b'{"tick":0,"t":[],"P":[],"traj_t":[],"positions":[],"sprayed":0,"overdose":0,'
                         b'"sent":4,"heard":12}')
    assert codec.decode(Status, st).transmitted == 4
    d = codec.decode(CommDiag, upgrade(CommDiag, (
        b'{"tick":1,"t":0.6,"sent":2,"offered":2,"delivered":1,"dropped":1,"in_flight":0,'
        b'"links":{"src":[0,1],"dst":[1,0],"sent":[1,1],"delivered":[1,0],"dropped":[0,1]},"agents":[]}')))
    assert (d.transmitted, d.links.offered) == (2, (1, 1))
    done = codec.decode(Done, upgrade(Done, (
        b'{"t":1.0,"ticks":2,"dropped":{},"rejected":0,"sent":4,"heard":6,"owed":8,'
        b'"comm":{"sent":4,"offered":8,"delivered":6,"dropped":2,"sent_by":{"0":2,"1":2},"samples_sent":10}}')))
    assert done.comm == CommTotals(transmitted=4, offered=8, delivered=6, dropped=2,
                                   transmitted_by={"0": 2, "1": 2}, samples_offered=10)


def test_a_done_from_before_the_radio_medium_keeps_its_counts():
    done = codec.decode(Done, upgrade(Done, b'{"t":1.0,"ticks":2,"dropped":{},"rejected":0,'
                                            b'"sent":4,"heard":6,"owed":8}'))
    assert done.comm == CommTotals(transmitted=4, offered=8, delivered=6, dropped=2)


@pytest.mark.parametrize("cls, msg", [
    (Status, Status(tick=0, t=(0.4,), P=(1.0,), traj_t=(), positions=(), sprayed=0.0, overdose=0.0, transmitted=3)),
    (CommDiag, CommDiag(tick=0, t=0.4, transmitted=1, offered=1, delivered=1, dropped=0, in_flight=0,
                        links=LinkCounts(src=(0,), dst=(1,), offered=(1,), delivered=(1,), dropped=(0,)), agents=())),
    (Done, Done(t=1.0, ticks=2, dropped={}, rejected=0, comm=CommTotals(transmitted=2))),
    (Rejected, Rejected(node="plant/0", total=0)),
])
def test_a_payload_of_this_version_comes_back_as_it_is(cls, msg):
    payload = codec.encode(msg)
    assert upgrade(cls, payload) is payload


@pytest.mark.parametrize("payload", [b"not json", b"[1,2]", b'{"sent":', b'"sent"', b""])
def test_what_is_no_old_payload_is_left_for_the_decoder(payload):
    for cls in (Status, CommDiag, Done):
        assert upgrade(cls, payload) == payload


def test_no_message_field_keeps_an_old_counter_name():
    from diffmas.bus.messages import ALL_TYPES

    old = {"sent", "owed", "sent_by", "samples_sent"}
    assert not [(t.__name__, f) for t in ALL_TYPES for f in t.__struct_fields__ if f in old]
    # The radio's counters live in CommTotals (Done.comm): Done repeats none of them.
    assert not {"transmitted", "offered", "delivered", "heard"} & set(Done.__struct_fields__)


# --- protocol version 1: a tick and a state per agent, joined into one AgentTick ---------

def test_the_fixture_speaks_protocol_version_1():
    rec = open_recording(OLD)
    topics = {ch.topic for ch in rec.channels.values()}
    assert {rec.keys.state_v1(i) for i in range(4)} <= topics
    assert not {rec.keys.agent_tick(i) for i in range(4)} & topics


def test_openloop_of_the_old_recording_gives_its_commands(monkeypatch):
    """This version's agents, fed the old ticks and states joined (recorder.legacy.agent_tick),
    decide what the recorded agents decided, every field of every command: the recorded
    ones were computed on another machine, so floats to CROSS_MACHINE_RTOL, the rest exactly."""
    from diffmas.cli import openloop as openloop_cmd

    seen = {}
    compare = openloop_cmd.compare

    def keep(recorded, rerun, tol, show):
        seen.update(recorded=recorded, rerun=rerun)
        return compare(recorded, rerun, tol, show)

    monkeypatch.setattr(openloop_cmd, "compare", keep)
    rep = openloop_cmd.openloop(str(OLD), [])
    assert (rep.compared, rep.missing) == (16, 0)

    def fields(cmds):
        return {f"tick {t} agent {a}": msgspec.structs.asdict(c) for (t, a), c in sorted(cmds.items())}

    assert_close(fields(seen["rerun"]), fields(seen["recorded"]), "openloop's commands against the recorded ones")


def test_a_joined_tick_holds_the_old_numbers_bit_for_bit():
    from diffmas.bus.messages import Tick
    from diffmas.recorder.legacy import BodyState, agent_tick

    rec = open_recording(OLD)
    k = rec.keys
    ticks = {codec.decode(Tick, m.data).tick: codec.decode(Tick, m.data) for _c, m in rec.messages({k.tick})}
    states = [codec.decode(BodyState, m.data) for _c, m in rec.messages({k.state_v1(i) for i in range(4)})]
    assert len(states) == 16 and any(s.heard for s in states)
    for s in states:  # the recorded numbers themselves, moved and not computed: exact
        at = agent_tick(ticks[s.tick], s)
        b = at.heard()
        assert list(zip(b.agent.tolist(), b.seq.tolist(), b.t.tolist(), map(tuple, b.position.tolist()))) == \
            [(x.agent, x.seq, x.t, x.position) for x in s.heard]
        assert at.readings().tobytes() == ticks[s.tick].readings().tobytes()
        assert (at.position, at.velocity, at.t, at.agent) == (s.position, s.velocity, s.t, s.agent)
    with pytest.raises(ValueError, match="do not make one"):
        agent_tick(ticks[1], next(s for s in states if s.tick == 0))


def test_the_foxglove_views_of_the_old_recording_draw_its_radio_links():
    """``diffmas replay --foxglove`` and the recorder's views read the old per-robot state key."""
    from diffmas.recorder.foxglove import FoxgloveViews

    rec = open_recording(OLD)
    views = FoxgloveViews(rec.keys)
    drawn = 0
    for ch, m in rec.messages():
        if views.wants(ch.topic):
            views.feed(ch.topic, m.data, m.log_time)
            drawn += ch.topic.endswith("/state")
    assert drawn == 16 and views.errors == 0
    assert views.links and all(len(v) <= 4 * 3 for v in views.links.values())
