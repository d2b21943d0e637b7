"""Channel models in the closed loop (in-process, so fast and exact): measured accounting,
reproducible lossy runs, range-limited runs, stale knowledge, kills and blackouts, and the
per-tick ``diag/comm`` diagnostics."""

from __future__ import annotations

import json

import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import CommDiag
from diffmas.report.metrics import metrics_json
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import PAPER, ROOT

COMM = ROOT / "scenarios" / "comm"
FOUR = PAPER / "grouping-4x4-mobile.toml"
TICKS = 23  # control ticks at 0.4, 0.6, ..., 4.8


def run(path, *sets, seed=None, diag=None):
    s = load_scenario(path, list(sets), seed)
    taps = ()
    if diag is not None:
        taps = ((Keys("inprocess").diag_comm, lambda k, p: diag.append(codec.decode(CommDiag, p))),)
    res = run_inprocess(assemble(s), taps=taps)
    return metrics_json(res, s, agent_processes=1, wall={})


def test_broadcast_accounting_is_exact():
    diag: list[CommDiag] = []
    c = run(FOUR, diag=diag)["comm"]
    assert c["transmitted"] == c["sent"] == 16 * TICKS
    assert c["offered"] == c["delivered"] == c["heard_total"] == 16 * 15 * TICKS
    assert c["dropped"] == c["in_flight"] == 0 and c["drop_ratio"] == 0.0
    assert c["certification_rate"] == 1.0 and c["covered_final"] == 1.0
    assert c["cell_error"]["max"] == 0.0  # everyone knows everyone: believed cell = true cell
    assert c["mean_neighbour_age"] == 0.0 and c["mean_neighbours"] == 15.0
    assert c["samples"]["drop_ratio"] == 0.0
    assert set(c["heard"].values()) == {15 * TICKS}
    assert len(diag) == TICKS and all(d.covered == 1.0 for d in diag)


def test_lossy_runs_reproduce_bit_for_bit_and_the_seed_matters():
    a = run(COMM / "bursty-4x4.toml")
    b = run(COMM / "bursty-4x4.toml")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    c = run(COMM / "bursty-4x4.toml", seed=2)
    assert c["comm"]["dropped"] != a["comm"]["dropped"]
    assert c["series"]["P"] != a["series"]["P"]


def test_bernoulli_drop_ratio_is_measured_within_three_points():
    c = run(COMM / "lossy-4x4.toml")["comm"]
    assert c["drop_ratio"] == pytest.approx(0.3, abs=0.03)
    assert c["delivered"] == c["heard_total"]  # what the medium delivered is what the agents heard
    assert c["offered"] == c["delivered"] + c["dropped"] + c["in_flight"]
    assert 0.0 < c["mean_neighbour_age"] < 1.0  # stale, within the expiry


def test_sensor_sample_loss_is_measured():
    c = run(FOUR, "comm.sensors.loss.model=bernoulli", "comm.sensors.loss.p=0.2")["comm"]
    assert c["samples"]["drop_ratio"] == pytest.approx(0.2, abs=0.01)
    assert c["dropped"] == 0  # beacons untouched


def test_range_limited_9x9_delivers_under_60_percent_and_does_the_job():
    b = run(PAPER / "grouping-9x9-mobile.toml")
    r = run(COMM / "range-9x9.toml")
    assert r["comm"]["delivered"] < 0.6 * b["comm"]["delivered"]
    assert r["P_final"] == pytest.approx(b["P_final"], rel=0.10)
    assert r["comm"]["certification_rate"] == 1.0
    assert r["comm"]["mean_neighbours"] < 0.6 * b["comm"]["mean_neighbours"]


def test_too_short_a_range_leaves_cells_uncertified_but_the_run_goes_on():
    # 4x4 spacing is 0.2: with range 0.15 nobody hears anybody at first.
    diag: list[CommDiag] = []
    m = run(FOUR, "comm.mode=range", "comm.range=0.15", diag=diag)
    c = m["comm"]
    assert diag[0].offered == diag[0].delivered == 0
    assert all(not a.certified and a.radius == pytest.approx(0.15) and a.neighbours == () for a in diag[0].agents)
    assert diag[0].covered < 0.5  # each robot keeps only the disk it can certify (radius 0.075)
    assert c["delivered"] < 0.2 * 16 * 15 * TICKS  # robots that gather come within range
    assert c["certification_rate"] < 0.5
    assert 0.0 < m["P_final"] < m["P_max"]


def test_latency_ages_the_knowledge():
    diag: list[CommDiag] = []
    c = run(FOUR, "comm.latency=0.2", diag=diag)["comm"]  # exactly one tick late
    assert c["in_flight"] == 16 * 15  # the last tick's beacons never land
    for d in diag[1:]:
        for a in d.agents:
            assert len(a.neighbours) == 15 and all(age == pytest.approx(0.2) for age in a.ages)
    assert diag[0].agents[0].neighbours == ()  # nothing has arrived at the first tick


def test_diag_comm_adds_up_to_the_totals():
    diag: list[CommDiag] = []
    m = run(COMM / "lossy-4x4.toml", diag=diag)
    c = m["comm"]
    assert [d.tick for d in diag] == list(range(TICKS))
    assert sum(d.delivered for d in diag) == c["delivered"]
    assert sum(d.dropped for d in diag) == c["dropped"]
    for d in diag:
        assert sum(d.links.offered) == d.offered and sum(d.links.delivered) == d.delivered
        assert sum(d.links.dropped) == d.dropped and d.transmitted == 16
        assert [a.agent for a in d.agents] == list(range(16))
        for a in d.agents:
            assert list(a.neighbours) == sorted(a.neighbours) and a.agent not in a.neighbours
            assert all(0.0 <= age <= 1.0 + 1e-9 for age in a.ages)  # comm.expiry = 1 s
            assert a.cell_error >= 0.0 and a.certified
    assert max(a.cell_error for d in diag for a in d.agents) == pytest.approx(c["cell_error"]["max"])


def test_killed_agent_is_named_and_the_others_cover_its_area():
    diag: list[CommDiag] = []
    m = run(COMM / "kill-4x4.toml", diag=diag)
    assert m["faults"]["died"] == [{"agent": 5, "tick": 8, "t": pytest.approx(2.0), "why": "lost liveliness",
                                    "planned_at": 2.0}]
    assert m["dropped_agents"] == {"5": 8}
    c = m["comm"]
    assert c["transmitted_by"]["5"] == 9  # ticks 0..8
    cover = {round(d.t, 3): d.covered for d in diag}
    assert cover[1.8] == 1.0
    assert cover[2.4] < 1.0  # the others still believe in robot 5 for comm.expiry = 1 s ...
    assert cover[3.4] == 1.0 and c["covered_final"] == 1.0  # ... then take its area over
    assert all(5 not in a.neighbours for d in diag if d.t > 3.01 for a in d.agents)
    assert 5 not in [a.agent for d in diag if d.t > 2.01 for a in d.agents]


def test_kill_in_process_is_deterministic():
    a = run(COMM / "kill-4x4.toml")
    b = run(COMM / "kill-4x4.toml")
    assert a["series"]["P"] == b["series"]["P"] and a["faults"] == b["faults"]


def test_blackout_silences_a_radio_and_the_others_forget_it():
    diag: list[CommDiag] = []
    c = run(COMM / "blackout-4x4.toml", diag=diag)["comm"]  # robot 5 dark in [1.0, 3.0): ticks 3..12
    assert c["transmitted_by"]["5"] == TICKS - 10
    assert c["heard"]["5"] == (TICKS - 10) * 15
    assert c["dropped"] == 10 * 15  # offered to 5 while it could not hear
    assert c["samples"]["drop_ratio"] == pytest.approx(10 / (16 * TICKS))
    for d in diag:
        knows5 = [5 in a.neighbours for a in d.agents if a.agent != 5]
        if d.t < 0.99 or d.t > 3.01:
            assert all(knows5), d.t
        elif 1.0 + 0.6 + 0.01 < d.t < 2.99:  # past comm.expiry, still dark
            assert not any(knows5), d.t


def test_diagnostics_off_publishes_nothing_and_keeps_the_totals():
    diag: list[CommDiag] = []
    m = run(COMM / "kill-4x4.toml", "comm.diagnostics=false", diag=diag)
    assert diag == []
    c = m["comm"]
    assert c["cell_error"]["mean"] is None and c["covered_final"] == 1.0
    assert m["faults"]["died"][0]["agent"] == 5
    # the medium delivered tick 8's beacons to robot 5, which died before it could report them
    assert c["delivered"] - c["heard_total"] == c["delivered_to"]["5"] - c["heard"]["5"] == 15
