"""`diffmas sweep scenarios/paper/grouping.toml` over real processes (one sweep, bounded in time).

Nine runs, two at a time, each forking its own router, plant, agent processes and recorder
on its own loopback port and run id. Checks what the issue asks the study to show: the
table, Table III within MAD <= 6 points and no cell over 12, mobile beats static in P_final
and P_integ for every grouping, the best mobile grouping is not the largest -- and that
each run's outputs are those of `diffmas run`, equal to the in-process run to 1e-9.
"""

from __future__ import annotations

import json

import pytest

from diffmas.scenario.root import load_scenario
from diffmas.sweeps.plan import METRICS, PAPER_TABLE_III
from tests.helpers import PAPER, run_cli
from tests.runcache import inprocess

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def grouping(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "grouping"
    proc = run_cli("sweep", str(PAPER / "grouping.toml"), "--out", str(out), timeout=420)
    assert proc.returncode == 0, proc.stderr
    return out, proc.stderr, json.loads((out / "table.json").read_text())


def test_table_reproduces_table_iii(grouping):
    out, _, table = grouping
    assert list(table["rows"]) == list(PAPER_TABLE_III)
    s = table["summary"]
    assert s["cells"] == 32 and s["undefined_cells"] == 0
    assert s["mad"] <= 6.0, s
    assert s["max_abs_deviation"] <= 12.0, s
    for label, row in table["rows"].items():
        for k in METRICS:
            assert row["deviation"][k] == pytest.approx(row[k] - PAPER_TABLE_III[label][k])
            assert row[k] == pytest.approx(100 * row["absolute"][k] / table["rows"]["1x1 static"]["absolute"][k])
    md = (out / "table.md").read_text()
    assert "| 4x4 mobile |" in md and "Mean absolute deviation over 32 cells" in md


def test_the_papers_findings_hold(grouping):
    f = grouping[2]["findings"]
    pairs = {p["mobile"]: p for p in f["mobile_beats_static"]}
    assert sorted(pairs) == ["2x2 mobile", "3x3 mobile", "4x4 mobile", "9x9 mobile"]
    for label, p in pairs.items():
        assert p["static"] == label.replace("mobile", "static") and p["P_final"] and p["P_integ"], p
    assert f["best_mobile_is_largest"] is False and f["best_mobile_P_final"] != "9x9 mobile"


def test_each_run_wrote_what_diffmas_run_writes(grouping):
    out, _, table = grouping
    for label, row in table["rows"].items():
        d = out / "runs" / label.replace(" ", "-")
        m = json.loads((d / "metrics.json").read_text())
        assert m["agent_processes"] == m["n_agents"] == row["n_agents"], label
        assert m["comm"]["dropped"] == 0
        for f in ("run.mcap", "pollution.png", "trajectories.png", "log.txt"):
            assert (d / f).stat().st_size > 0, (label, f)
        assert row["absolute"]["P_final"] == m["P_final"]
    for f in ("table.png", "trajectories.png", "layout.png", "pollution-mobile.png", "pollution-all.png"):
        assert (out / f).stat().st_size > 1000, f
    assert table["wall"]["runner"] == "processes" and table["wall"]["jobs"] == 2 and table["wall"]["runs"] == 9
    assert set(table["table_i"]) == {"2x2 mobile", "3x3 mobile", "4x4 mobile"}


@pytest.mark.parametrize("name", ["grouping-2x2-static", "grouping-4x4-mobile"])
def test_concurrent_process_runs_equal_inprocess(grouping, name):
    """Two runs at a time did not cross-talk: each equals its in-process run to 1e-9."""
    out = grouping[0]
    m = json.loads((out / "runs" / name.removeprefix("grouping-") / "metrics.json").read_text())
    ref = inprocess(load_scenario(PAPER / f"{name}.toml"))
    assert len(m["series"]["P"]) == len(ref.P)
    assert max(abs(a - b) for a, b in zip(m["series"]["P"], ref.P)) <= 1e-9


def test_progress_and_summary_lines(grouping):
    err = grouping[1]
    assert "9 runs, 2 at a time, over processes" in err and "[9/9]" in err
    assert "MAD" in err and "not the largest" in err
