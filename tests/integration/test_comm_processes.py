"""Channel models and faults over real processes (each test bounded in time).

A lossy run is decided by the plant's medium and each agent's sample channel from the seed
and the message identities alone, so over processes — with a shuffled start — it equals the
in-process run bit for bit.  A killed agent process is dropped and the run completes.
"""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from tests.helpers import ROOT, read_metrics, run_cli

pytestmark = pytest.mark.integration

COMM = ROOT / "scenarios" / "comm"
VARIES = ("wall_s", "agent_processes")


def _run(tmp_path, name, scenario, *extra, timeout=180.0):
    out = tmp_path / name
    proc = run_cli("run", str(scenario), "--out", str(out), "--quiet", "--no-plots", *extra, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return read_metrics(out), out, proc


def _same(a, b):
    strip = lambda m: json.dumps({k: v for k, v in m.items() if k not in VARIES}, sort_keys=True)  # noqa: E731
    return strip(a) == strip(b)


def test_lossy_bursty_run_over_processes_equals_inprocess(tmp_path):
    a, out, _ = _run(tmp_path, "p", COMM / "bursty-4x4.toml", "--shuffle-start", "5")
    b, _, _ = _run(tmp_path, "i", COMM / "bursty-4x4.toml", "--inprocess")
    assert a["agent_processes"] == 16 and b["agent_processes"] == 1
    assert a["comm"]["dropped"] > 0 and a["comm"]["samples"]["drop_ratio"] > 0
    assert _same(a, b)
    # the diagnostics are in the recording, one per tick
    with open(out / "run.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {ch.topic: ch.id for ch in summary.channels.values()}
    diag = [t for t in topics if t.endswith("/diag/comm")]
    assert len(diag) == 1
    assert summary.statistics.channel_message_counts[topics[diag[0]]] == 23


def test_killing_one_of_16_agents_mid_run(tmp_path):
    m, _, proc = _run(tmp_path, "k", COMM / "kill-4x4.toml")
    assert "faults.kill: SIGKILL agent-5" in proc.stderr
    died = m["faults"]["died"]
    assert [d["agent"] for d in died] == [5] and died[0]["planned_at"] == 2.0
    # The kill lands once the launcher sees t >= 2.0 (how much later depends on the
    # machine's load, so no upper bound but the run's end); the plant drops the agent at
    # the tick it waits on, and names that tick and its time.
    assert died[0]["why"] == "lost liveliness" and 2.0 - 1e-9 <= died[0]["t"] < 5.0
    assert died[0]["t"] == pytest.approx(0.4 + 0.2 * died[0]["tick"], abs=1e-9)
    assert m["dropped_agents"].keys() == {"5"}
    assert m["agent_processes"] == 16 and len(m["series"]["t"]) == 2501
    assert m["comm"]["covered_final"] == 1.0  # the others' cells cover its area
    assert m["comm"]["transmitted_by"]["5"] < m["comm"]["transmitted_by"]["4"] == 23


@pytest.mark.timeout(600)  # two runs, one of 81 agent processes: longer than the default under load
def test_range_limited_9x9_over_81_processes_equals_inprocess(tmp_path):
    a, _, _ = _run(tmp_path, "p", COMM / "range-9x9.toml", "--set", "recorder.enabled=false", timeout=300.0)
    b, _, _ = _run(tmp_path, "i", COMM / "range-9x9.toml", "--set", "recorder.enabled=false", "--inprocess")
    assert a["agent_processes"] == 81
    assert _same(a, b)
    assert a["comm"]["certification_rate"] == 1.0
    assert a["comm"]["delivered"] < 0.6 * 81 * 80 * 23


@pytest.mark.timeout(600)  # two runs, one of 81 agent processes: longer than the default under load
def test_keyed_beacons_over_81_processes_equal_the_plant_medium(tmp_path):
    # Robots exchange beacons over Zenoh on spatial keys, each subscribed to the cells
    # within its range (+ margin); the medium still decides who hears what, so the run is
    # the in-process run over the plant's medium, bit for bit — under loss and latency too.
    lossy = ("--set", "comm.range=0.25", "--set", "comm.loss.model='bernoulli'", "--set", "comm.loss.p=0.2",
             "--set", "comm.latency=0.25", "--set", "recorder.enabled=false")
    a, _, _ = _run(tmp_path, "k", COMM / "range-9x9.toml", "--set", "comm.beacons='keyed'", *lossy, timeout=300.0)
    b, _, _ = _run(tmp_path, "p", COMM / "range-9x9.toml", "--inprocess", *lossy)
    assert a["agent_processes"] == 81
    keyed = a["comm"].pop("keyed")
    assert a["comm"].pop("beacons") == "keyed" and b["comm"].pop("beacons") == "plant"
    assert a["resolved_scenario"]["comm"].pop("beacons") == "keyed"
    b["resolved_scenario"]["comm"].pop("beacons")
    assert _same(a, b)
    assert keyed["missing"] == 0
    # What Zenoh delivered grows with the neighbourhood, not the swarm: well under the
    # 80 other robots per tick, and at least what the robots heard.
    assert a["comm"]["heard_total"] <= keyed["received_total"]
    assert keyed["received_per_agent_tick"] < 0.5 * 80


def test_keyed_beacons_between_hosted_agents_equal_the_plant_medium(tmp_path):
    # Robots hosted by one process (--agents-per-process) hear each other's keyed beacons
    # through their shared session, as robots in separate processes do through the router.
    lossy = ("--set", "comm.range=0.25", "--set", "comm.loss.model='bernoulli'", "--set", "comm.loss.p=0.2",
             "--set", "comm.latency=0.25", "--set", "recorder.enabled=false")
    a, _, _ = _run(tmp_path, "k", COMM / "range-9x9.toml", "--set", "comm.beacons='keyed'", *lossy,
                   "--agents-per-process", "9", "--shuffle-start", "2", timeout=300.0)
    b, _, _ = _run(tmp_path, "p", COMM / "range-9x9.toml", "--inprocess", *lossy)
    assert a["agent_processes"] == 9
    keyed = a["comm"].pop("keyed")
    a["comm"].pop("beacons"), b["comm"].pop("beacons")
    a["resolved_scenario"]["comm"].pop("beacons"), b["resolved_scenario"]["comm"].pop("beacons")
    assert _same(a, b)
    assert keyed["missing"] == 0 and a["comm"]["heard_total"] <= keyed["received_total"]
