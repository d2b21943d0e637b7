"""``diffmas.Recording`` (diffmas/recording.py): a recording read from Python.

On the session's in-memory recording (``memrec``: this version, with the Foxglove views),
on the protocol-1 recording of ``tests/recorder/test_legacy.py`` (older field names, the
robots' ``agent/<id>/state``) and on small files written here with the project's writer
(payloads that do not decode, log times out of file order).  What it gives is checked
against the project's reader and codec and against ``diffmas analyze``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick, Command, Done, Message
from diffmas.recorder.foxglove import POLLUTION_SCHEMA, TOPIC_POLLUTION
from diffmas.recorder.legacy import BodyState
from diffmas.recorder.reader import BadRecording, open_recording
from diffmas.recorder.writer import McapLog
from diffmas.recording import Recording
from diffmas.scenario.root import Scenario
from tests.helpers import ROOT, read_metrics, run_cli
from tests.recorder.memrec_fixture import MemoryRecording, memrec  # noqa: F401

OLD = ROOT / "tests" / "recorder" / "data" / "lossy-2x2-62eb73b.mcap"
CMD_COLUMNS = ["topic", "log_time_ns", "tick", "t", "agent", "acceleration_x", "acceleration_y", "spray", "cell_size",
               "heard", "radius", "certified", "samples", "received", "missing", "unavoidable"]


def _reader_counts(path: Path) -> dict[str, int]:
    """Messages per topic, counted through the project's reader."""
    rec = open_recording(path)
    counts = {ch.topic: 0 for ch in rec.channels.values()}
    for ch, _msg in rec.messages():
        counts[ch.topic] += 1
    return counts


def test_importing_it_loads_neither_mcap_nor_pandas_nor_numpy():
    code = "import sys, diffmas.recording; print([m for m in ('mcap', 'pandas', 'numpy') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("which", ["memrec", "old"])
def test_topics_and_counts_are_the_readers(which, memrec: MemoryRecording):
    path = memrec.path if which == "memrec" else OLD
    with Recording(path) as rec:
        topics = rec.topics
    assert topics == _reader_counts(path)
    assert list(topics) == sorted(topics)
    if which == "memrec":
        assert topics[TOPIC_POLLUTION] > 0 and topics[memrec.keys.cmd(0)] > 0  # views and bus both


def test_the_scenario_and_run_id_are_the_recorded_ones(memrec: MemoryRecording):
    with Recording(memrec.path) as rec:
        assert isinstance(rec.scenario, Scenario)
        assert rec.scenario.n_agents == memrec.n_agents and rec.scenario.duration == 2.0
        assert rec.run_id == "mem"
        assert rec.metadata["diffmas.run"]["run_id"] == "mem"
    assert Recording(OLD).run_id == "old"


def test_messages_of_a_glob_decode_to_their_type_in_log_time_order(memrec: MemoryRecording):
    rec = Recording(memrec.path)
    got = list(rec.messages("*/agent/*/cmd"))
    want = sum(n for t, n in rec.topics.items() if t.endswith("/cmd"))
    assert len(got) == want > 0 and rec.skipped == 0
    assert all(isinstance(m, Command) and t == memrec.keys.cmd(m.agent) for t, _ns, m in got)
    times = [ns for _t, ns, _m in got]
    assert times == sorted(times)
    ticks = list(rec.messages("*/agent/0/tick"))
    assert ticks and all(isinstance(m, AgentTick) and m.agent == 0 for _t, _ns, m in ticks)
    views = list(rec.messages("foxglove/pollution"))
    assert len(views) == rec.topics[TOPIC_POLLUTION] and all(set(m) == {"t", "P"} for _t, _ns, m in views)
    everything = list(rec.messages())
    assert len(everything) == sum(rec.topics.values()) and rec.skipped == 0
    times = [ns for _t, ns, _m in everything]
    assert times == sorted(times)
    assert all(isinstance(m, Message) == t.startswith("diffmas/") for t, _ns, m in everything)
    assert list(rec.messages("no/such/*")) == []
    rec.close()


def test_the_protocol_1_recording_reads_in_this_versions_types():
    with Recording(OLD) as rec:
        states = list(rec.messages("*/agent/*/state"))
        assert len(states) == 16 and all(isinstance(m, BodyState) for _t, _ns, m in states)
        ((_t, _ns, done),) = rec.messages("*/clock/done")
        assert isinstance(done, Done) and done.comm is not None and done.comm.transmitted > 0  # `sent` upgraded
        assert sum(1 for _ in rec.messages()) == 53 and rec.skipped == 0


def _small_file(path: Path) -> Keys:
    """A recording of four commands (one not JSON, one out of range), log times out of
    file order, and two pollution views (one not a JSON object)."""
    keys = Keys("bad")

    def cmd(tick: int, spray: float) -> bytes:
        return codec.encode(Command(tick=tick, t=0.1 * tick, agent=0, acceleration=(1.0, -2.0), spray=spray))

    with open(path, "wb") as f:
        log = McapLog(f)
        log.metadata("diffmas.run", {"run_id": "bad"})
        c = log.channel(keys.cmd(0), log.bus_schema(Command))
        v = log.channel(TOPIC_POLLUTION, log.schema("diffmas.view.Pollution", json.dumps(POLLUTION_SCHEMA).encode()),
                        origin="derived")
        bad_range = cmd(2, 1.0).replace(b'"spray":1.0', b'"spray":-1.0')
        log.write([c, c, c, c, v, v], [cmd(3, 0.5), b"{not json", bad_range, cmd(1, 0.25), b"[1, 2]", b'{"t": 0.1, "P": 2.0}'],
                  [30, 10, 20, 5, 7, 8], [0, 0, 0, 0, 0, 0])
        log.close()
    return keys


def test_a_payload_that_does_not_decode_is_skipped_and_counted(tmp_path):
    keys = _small_file(tmp_path / "bad.mcap")
    with Recording(tmp_path / "bad.mcap") as rec:
        assert rec.topics == {keys.cmd(0): 4, TOPIC_POLLUTION: 2}
        got = list(rec.messages())
        assert [(t, ns) for t, ns, _m in got] == [(keys.cmd(0), 5), (TOPIC_POLLUTION, 8), (keys.cmd(0), 30)]
        assert [m.tick for _t, _ns, m in got if isinstance(m, Command)] == [1, 3]
        assert rec.skipped == 3  # not JSON, spray out of range, a view that is no object
        frame = rec.frame("*/cmd")
        assert list(frame["tick"]) == [1, 3] and rec.skipped == 5
        assert list(frame["acceleration_y"]) == [-2.0, -2.0]


def test_the_frame_of_the_commands_is_every_command(memrec: MemoryRecording):
    rec = Recording(memrec.path)
    frame = rec.frame("*/agent/*/cmd")
    assert list(frame.columns) == CMD_COLUMNS
    reader = open_recording(memrec.path)
    want = sorted(((m.log_time, ch.topic, codec.decode(Command, m.data)) for ch, m in reader.messages()
                   if ch.topic.endswith("/cmd")), key=lambda r: r[0])
    assert len(frame) == len(want) == sum(n for t, n in rec.topics.items() if t.endswith("/cmd"))
    assert list(frame["log_time_ns"]) == [ns for ns, _t, _c in want]
    assert list(frame["topic"]) == [t for _ns, t, _c in want]
    assert list(frame["agent"]) == [c.agent for _ns, _t, c in want]
    assert list(frame["acceleration_x"]) == [c.acceleration[0] for _ns, _t, c in want]
    assert list(frame["acceleration_y"]) == [c.acceleration[1] for _ns, _t, c in want]
    assert list(frame["spray"]) == [c.spray for _ns, _t, c in want]
    views = rec.frame(TOPIC_POLLUTION)
    assert list(views.columns) == ["topic", "log_time_ns", "t", "P"] and len(views) == rec.topics[TOPIC_POLLUTION]


def test_a_glob_of_two_types_or_none_is_refused(memrec: MemoryRecording):
    with Recording(memrec.path) as rec:
        with pytest.raises(ValueError, match="message types") as err:
            rec.frame("*/agent/0/*")
        assert "diffmas.Command" in str(err.value) and "diffmas.AgentTick" in str(err.value)
        with pytest.raises(ValueError, match="foxglove.Grid"):
            rec.frame("foxglove/*")
        with pytest.raises(ValueError, match="no topic matches"):
            rec.frame("*/agent/*/nothing")


def test_the_frame_without_pandas_names_the_extra(memrec: MemoryRecording, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` raises ImportError
    with Recording(memrec.path) as rec, pytest.raises(ImportError, match=r"pip install 'diffmas\[analysis\]'"):
        rec.frame("*/agent/*/cmd")


@pytest.mark.parametrize("which", ["memrec", "old"])
def test_metrics_are_diffmas_analyzes(which, memrec: MemoryRecording, tmp_path):
    path = memrec.path if which == "memrec" else OLD
    ran = run_cli("analyze", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--quiet")
    assert ran.returncode == 0, ran.stderr
    with Recording(path) as rec:
        got = rec.metrics()
    assert json.loads(json.dumps(got)) == read_metrics(tmp_path / "out")
    if which == "memrec":
        assert got["P_final"] == memrec.metrics["P_final"]


def test_a_file_that_is_no_recording_is_a_bad_recording_naming_it(tmp_path):
    assert issubclass(BadRecording, ValueError)
    with pytest.raises(BadRecording, match="missing.mcap: no such file"):
        Recording(tmp_path / "missing.mcap")
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(BadRecording, match="text.mcap: not an MCAP file"):
        Recording(tmp_path / "text.mcap")


def test_closing_ends_every_use(memrec: MemoryRecording):
    with Recording(memrec.path) as rec:
        it = rec.messages()
        next(it)
    assert rec.closed and list(it) == []  # the open iteration is closed with the file
    for use in (lambda: rec.topics, lambda: rec.messages(), lambda: rec.metrics(), lambda: rec.frame("*")):
        with pytest.raises(ValueError, match="closed"):
            use()
    rec.close()  # twice: harmless


def test_a_damaged_chunk_is_a_bad_recording_naming_recover(tmp_path):
    data = bytearray(OLD.read_bytes())
    chunk = open_recording(OLD).summary.chunk_indexes[0]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle:middle + 50] = bytes(b ^ 0xFF for b in data[middle:middle + 50])
    (tmp_path / "damaged.mcap").write_bytes(bytes(data))
    with Recording(tmp_path / "damaged.mcap") as rec, pytest.raises(BadRecording, match="damaged.*diffmas recover"):
        list(rec.messages())
