"""The sweep's resume, tidy table and progress (diffmas/sweeps/resume.py, runs_table.py,
sweep_progress.py, sweep_study.py), fast: in-process sweeps over the in-memory bus."""

from __future__ import annotations

import csv
import json

import pytest

from diffmas.cli import sweep as sweep_cmd
from diffmas.cli.main import build_parser
from diffmas.exits import BadInput
from diffmas.sweeps.cluster import check_address
from diffmas.sweeps.progress import Progress
from diffmas.sweeps.resume import RunRecord, commit, finished, fresh_partial, run_hash, scenario_hash
from diffmas.sweeps.runs_table import scalar_metrics
from tests.diffmas.small_sweep import small


def _args(*argv):
    return build_parser().parse_args(["sweep", *argv])


def _sweep(path, out, *extra):
    assert sweep_cmd.main(_args(path, "--out", str(out), "--inprocess", "--quiet", "--no-plots", *extra)) == 0
    return json.loads((out / "table.json").read_text())


def test_resume_skips_finished_runs_and_reruns_a_changed_one(tmp_path):
    path = small(tmp_path)
    out = tmp_path / "out"
    first = _sweep(path, out)
    assert first["wall"]["skipped"] == 0 and len(first["wall"]["per_run_s"]) == 3
    again = _sweep(path, out, "--resume")
    assert again["wall"]["skipped"] == 3 and again["wall"]["per_run_s"] == {}
    assert {k: r["absolute"] for k, r in again["rows"].items()} == {k: r["absolute"] for k, r in first["rows"].items()}
    # A changed scenario (another duration for one row) has another hash: that run reruns.
    text = (tmp_path / "s.toml").read_text()
    head, sep, tail = text.rpartition('set = ["duration=1.0", "recorder.enabled=false"]')
    (tmp_path / "s.toml").write_text(head + 'set = ["duration=1.2", "recorder.enabled=false"]' + tail)
    changed = _sweep(path, out, "--resume")
    assert changed["wall"]["skipped"] == 2 and list(changed["wall"]["per_run_s"]) == ["2x2-mobile"]
    m = json.loads((out / "runs" / "2x2-mobile" / "metrics.json").read_text())
    assert m["resolved_scenario"]["duration"] == 1.2


def test_a_run_without_its_record_is_not_finished(tmp_path):
    path = small(tmp_path)
    out = tmp_path / "out"
    _sweep(path, out)
    (out / "runs" / "1x1-static" / "run.json").unlink()  # as if it had been cut short
    (out / ".partial" / "2x2-static").mkdir(parents=True)  # a leftover of an interrupted run
    (out / ".partial" / "2x2-static" / "metrics.json").write_text("{}")
    t = _sweep(path, out, "--resume")
    assert sorted(t["wall"]["per_run_s"]) == ["1x1-static"] and not (out / ".partial").exists()


def test_commit_replaces_the_old_directory_and_failed_runs_have_no_record(tmp_path):
    d = fresh_partial(tmp_path, "r")
    (d / "metrics.json").write_text("{}")
    rec = RunRecord("r", "R", "h", "done", 1, 1.0, "host", "local", "id")
    final = commit(tmp_path, rec)
    assert final == tmp_path / "runs" / "r" and json.loads((final / "run.json").read_text())["hash"] == "h"
    assert finished(tmp_path, "r", "h") is not None and finished(tmp_path, "r", "other") is None
    d = fresh_partial(tmp_path, "r")
    (d / "log.txt").write_text("boom")
    commit(tmp_path, RunRecord("r", "R", "h", "failed", 2, 1.0, "host", "local", "id", error="boom"))
    assert sorted(p.name for p in final.iterdir()) == ["log.txt"] and finished(tmp_path, "r", "h") is None


def test_the_planned_hash_equals_the_hash_of_what_the_run_wrote(tmp_path):
    from diffmas.sweeps.plan import load_sweep, plan_sweep

    path = small(tmp_path)
    out = tmp_path / "out"
    _sweep(path, out)
    for r in plan_sweep(load_sweep(path), path).runs:
        m = json.loads((out / "runs" / r.name / "metrics.json").read_text())
        assert scenario_hash(m["resolved_scenario"], m["seed"]) == run_hash(r.scenario)


def test_runs_csv_one_row_per_run(tmp_path):
    path = small(tmp_path)
    out = tmp_path / "out"
    _sweep(path, out)
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["label"] for r in rows] == ["1x1 static", "2x2 static", "2x2 mobile"]
    cols = list(rows[0])
    assert cols[:4] == ["run", "label", "status", "seed"]
    # swept: what differs between the runs' resolved scenarios (not what they share)
    assert {"agents.grid", "agents.mobile", "agents.spray_gain"} <= set(cols) and "plant.dt" not in cols
    assert "comm.heard.0" not in cols and "series.P" not in cols  # per-robot maps and series stay in metrics.json
    for r in rows:
        m = json.loads((out / "runs" / r["run"] / "metrics.json").read_text())
        assert float(r["P_integ"]) == m["P_integ"]
        assert float(r["comm.cell_error.mean"]) == m["comm"]["cell_error"]["mean"]
        assert r["worker"] == "local" and r["host"] and r["attempts"] == "1" and float(r["sweep_wall_s"]) > 0


def test_scalar_metrics():
    m = {"P_final": 1.5, "mobile": True, "series": {"t": [0.0]}, "resolved_scenario": {"seed": 1},
         "comm": {"mode": "broadcast", "heard": {"0": 3, "1": 4}, "cell_error": {"mean": 0.1, "unit": "area"}},
         "rejected": {"agent/0": {"total": 0}}, "faults": {"died": []}}
    assert scalar_metrics(m) == {"P_final": 1.5, "mobile": True, "comm.cell_error.mean": 0.1}


def test_progress_line_and_summary():
    now = [0.0]
    lines: list[str] = []
    p = Progress(4, lines.append, skipped=1, clock=lambda: now[0])
    p.started("a")
    p.started("b")
    now[0] = 10.0
    p.finished("a", "A")
    assert lines[-1] == "  [2/4] A | 1 running, 0 failed, ETA 0:20"
    p.retry("b", "b: failed with status 1")
    p.fail("b", "b failed")
    assert "0 running, 1 failed" in lines[-1]
    assert p.summary()[0] == ("1 of 3 runs finished (1 already finished, skipped by --resume); retries: 1 (b x1); "
                              "failed: 1")


@pytest.mark.parametrize("bad", ["127.0.0.1:8786", "http://127.0.0.1:8786", "tcp://127.0.0.1", "tcp://:8786",
                                 "tcp://127.0.0.1:99999", "tcp://127.0.0.1:8786/x"])
def test_bad_cluster_addresses_are_bad_input(bad, tmp_path, capsys):
    with pytest.raises(BadInput, match="--cluster"):
        check_address(bad)
    assert sweep_cmd.main(_args(small(tmp_path), "--out", str(tmp_path / "o"), "--cluster", bad)) == 2
    assert f"--cluster {bad}" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_cluster_and_inprocess_exclude_each_other(tmp_path, capsys):
    assert sweep_cmd.main(_args(small(tmp_path), "--inprocess", "--cluster", "tcp://127.0.0.1:8786")) == 2
    assert "drop --inprocess" in capsys.readouterr().err
    assert check_address("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"


def test_no_recordings_disables_the_recorder_of_every_run(tmp_path):
    path = small(tmp_path).replace("s.toml", "s.toml")
    (tmp_path / "s.toml").write_text((tmp_path / "s.toml").read_text().replace(', "recorder.enabled=false"', ""))
    plain = sweep_cmd.validate(_args(path))
    req = sweep_cmd.validate(_args(path, "--no-recordings"))
    assert all(r.scenario.recorder.enabled for r, _ in plain.runs)
    for r, rreq in req.runs:
        assert not r.scenario.recorder.enabled and not rreq.scenario.recorder.enabled
        assert r.overrides[-1] == "recorder.enabled=false"
