"""`diffmas sweep --cluster`: a real `dask scheduler` and two `dask worker` processes on loopback.

A reduced paper sweep (four groupings of Table III, 1 s of simulated time each, set by the
sweep's overrides) runs once locally and once on the cluster: the table rows are equal to
1e-9 and runs.csv holds one row per run with that run's metrics.json. Then the faults: a
worker SIGKILLed mid-run (the run is retried and the results equal the clean sweep's), a
run failing on every try (the others finish, exit 1, the run and its logs named), an
unreachable scheduler (exit 2, bounded, naming the address), two sweeps on the cluster at
once, and Ctrl-C (the runs on the workers stop within 5 s; --resume then runs only the
missing ones and equals the clean sweep). The cluster is started once for the module.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from harness.daskprocs import DaskProcs, free_port, kill_tree, run_processes
from harness.sweepfiles import NAMES, assert_rows_equal, reduced, rows
from tests.helpers import PAPER, ROOT, run_cli

pytest.importorskip("distributed", reason="dask[distributed] is not installed (the test extra has it)")

pytestmark = pytest.mark.integration

SWEEP_TIMEOUT_S = 240


def start_sweep(*args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "diffmas", "sweep", *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    procs = DaskProcs(tmp_path_factory.mktemp("dask"))
    try:
        procs.scheduler()
        procs.worker("w1")
        procs.worker("w2")
        procs.wait_workers(2)
        yield procs
    finally:
        procs.stop()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    out = tmp / "out"
    proc = run_cli("sweep", reduced(tmp), "--out", str(out), "--no-plots", "--quiet", timeout=SWEEP_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "table.json").read_text())


@pytest.fixture(scope="module")
def on_cluster(cluster, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cluster")
    out = tmp / "out"
    # Two robots' agents per process on the workers: the table is still the local one's.
    proc = run_cli("sweep", reduced(tmp), "--out", str(out), "--no-plots", "--cluster", cluster.address,
                   "--agents-per-process", "2", timeout=SWEEP_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr + cluster.log()
    return out, proc.stderr, json.loads((out / "table.json").read_text())


def test_cluster_table_equals_the_local_sweeps(local, on_cluster):
    out, err, table = on_cluster
    assert_rows_equal(rows(table), rows(local))
    hosts = {name: json.loads((out / "runs" / name / "metrics.json").read_text())["agent_processes"]
             for name in NAMES}
    assert hosts == {"1x1-static": 1, "2x2-static": 2, "2x2-mobile": 2, "3x3-mobile": 5}
    assert table["wall"]["runner"] == "cluster" and table["wall"]["retried"] == {}
    assert len(table["wall"]["workers"]) == 2, table["wall"]  # both workers took runs
    assert "4 runs, on the Dask cluster at tcp://127.0.0.1:" in err and "[4/4]" in err
    assert "running, 0 failed" in err and "ETA" in err and "retries: 0; failed: 0" in err


def test_runs_csv_has_one_row_per_run_with_its_metrics(cluster, on_cluster):
    out, _, table = on_cluster
    with open(out / "runs.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert [r["run"] for r in got] == NAMES
    workers = set(cluster.wait_workers(2))
    for row in got:
        d = out / "runs" / row["run"]
        m = json.loads((d / "metrics.json").read_text())
        assert row["status"] == "done" and int(row["seed"]) == m["seed"] == 1
        for k in ("P_max", "t_max", "P_final", "P_integ", "sprayed", "comm.drop_ratio", "wall_s.total"):
            v = m
            for part in k.split("."):
                v = v[part]
            assert float(row[k]) == v, (row["run"], k)  # exact: shortest round-trip text
        assert int(row["n_agents"]) == m["n_agents"] and row["mobile"] == str(m["mobile"])
        assert int(row["agents.grid"]) == m["resolved_scenario"]["agents"]["grid"]  # a swept parameter
        assert row["worker"] in workers and row["host"] and int(row["attempts"]) == 1
        for f in ("run.mcap", "log.txt", "run.json"):  # sent back over Dask: no shared file system
            assert (d / f).is_file(), (row["run"], f)
        assert (d / "run.mcap").stat().st_size > 1000
    assert not (out / ".partial").exists()
    pq = pytest.importorskip("pyarrow.parquet")
    t = pq.read_table(out / "runs.parquet").to_pylist()
    assert [r["run"] for r in t] == NAMES and [r["P_final"] for r in t] == [float(r["P_final"]) for r in got]


def test_a_worker_killed_mid_run_is_retried_and_the_results_equal(cluster, local, tmp_path):
    pids = cluster.wait_workers(2)
    out = tmp_path / "out"
    proc = start_sweep(reduced(tmp_path), "--out", str(out), "--no-plots", "--cluster", cluster.address)
    try:
        victim, end = None, time.monotonic() + 60
        while victim is None and time.monotonic() < end and proc.poll() is None:
            # a worker whose run's processes are up: its diffmas run has forked the nodes
            victim = next((pid for pid in pids.values() if len(run_processes(pid)) >= 3), None)
            time.sleep(0.05)
        assert victim is not None, "no run started on a worker"
        time.sleep(0.5)
        kill_tree(victim)  # the worker process, its run server and its run's processes
        _, err = proc.communicate(timeout=SWEEP_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err + cluster.log()
    table = json.loads((out / "table.json").read_text())
    # The killed worker's run is retried; with one thread a Dask worker may also hold the
    # next run queued (worker saturation), which is retried too: one or two, never none.
    retried = sum(table["wall"]["retried"].values())
    assert 1 <= retried <= 2, table["wall"]
    assert "its worker was lost; Dask runs it again" in err and f"retries: {retried}" in err
    assert_rows_equal(rows(table), rows(local))
    cluster.wait_workers(2)  # the nanny has started a new worker process


def test_a_run_failing_every_try_fails_alone(cluster, tmp_path):
    # 1x1 static for 1000 s of simulated time cannot finish within run_timeout: it is
    # interrupted, started again (retries = 1), interrupted again.
    path = tmp_path / "fail.toml"
    path.write_text(f"""
name = "one-fails"
baseline = "ok"
run_timeout = 10.0
retries = 1
[[runs]]
label = "ok"
scenario = "{PAPER}/grouping-2x2-mobile.toml"
set = ["duration=0.6"]
[[runs]]
label = "never"
scenario = "{PAPER}/grouping-1x1-static.toml"
set = ["duration=1000.0", "recorder.enabled=false"]
""")
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = run_cli("sweep", str(path), "--out", str(out), "--no-plots", "--cluster", cluster.address,
                   timeout=SWEEP_TIMEOUT_S)
    assert proc.returncode == 1, proc.stderr
    assert time.monotonic() - t0 < 90
    err = proc.stderr
    assert "run 'never' (never) timed out after 10 s" in err and "after 2 attempts" in err, err
    assert "1 of 2 runs failed (never)" in err
    assert (out / "runs" / "never" / "log.txt").is_file() and (out / "runs" / "never" / "log.attempt1.txt").is_file()
    assert not (out / "runs" / "never" / "run.json").exists()  # never taken for a finished run
    assert (out / "runs" / "ok" / "run.json").is_file() and (out / "runs" / "ok" / "metrics.json").is_file()
    with open(out / "runs.csv", newline="") as fh:
        got = {r["run"]: r for r in csv.DictReader(fh)}
    assert got["ok"]["status"] == "done" and got["ok"]["P_final"]
    assert got["never"]["status"] == "failed" and got["never"]["P_final"] == "" and got["never"]["attempts"] == "2"
    assert not (out / "table.json").exists()


def test_an_unreachable_scheduler_exits_2_naming_it(tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    proc = run_cli("sweep", reduced(tmp_path), "--out", str(tmp_path / "out"), "--cluster", address, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert time.monotonic() - t0 < 30
    assert f"--cluster {address}: cannot reach the Dask scheduler" in proc.stderr
    bad = run_cli("sweep", reduced(tmp_path), "--cluster", "127.0.0.1:8786", timeout=60)
    assert bad.returncode == 2 and "expected tcp://HOST:PORT" in bad.stderr


def test_two_sweeps_on_one_cluster_do_not_mix(cluster, tmp_path):
    outs, procs = {}, {}
    for dur in ("0.6", "0.8"):
        outs[dur] = tmp_path / f"out{dur}"
        procs[dur] = start_sweep(reduced(tmp_path, f"s{dur}.toml", sets=f'"duration={dur}"', runs=2), "--out",
                                 str(outs[dur]), "--no-plots", "--quiet", "--cluster", cluster.address)
    for p in procs.values():
        _, err = p.communicate(timeout=SWEEP_TIMEOUT_S)
        assert p.returncode == 0, err + cluster.log()
    ids = set()
    for dur, out in outs.items():
        table = json.loads((out / "table.json").read_text())
        ids.add(table["wall"]["sweep_id"])
        assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(NAMES[:2])
        for name in NAMES[:2]:
            m = json.loads((out / "runs" / name / "metrics.json").read_text())
            assert m["resolved_scenario"]["duration"] == float(dur)
            assert m["series"]["t"][-1] == pytest.approx(float(dur))
            rec = json.loads((out / "runs" / name / "run.json").read_text())
            assert rec["sweep_id"] == table["wall"]["sweep_id"]
    assert len(ids) == 2


def test_ctrl_c_stops_the_cluster_runs_then_resume_runs_only_the_missing(cluster, local, tmp_path):
    pids = cluster.wait_workers(2)
    path = reduced(tmp_path)
    out = tmp_path / "out"
    proc = start_sweep(path, "--out", str(out), "--no-plots", "--cluster", cluster.address)
    try:
        end = time.monotonic() + 120
        # halfway: some runs finished, the next ones running on both workers
        while time.monotonic() < end and proc.poll() is None:
            done = len(list((out / "runs").glob("*/run.json")))
            busy = sum(len(run_processes(pid)) >= 3 for pid in pids.values())
            if done >= 1 and busy >= 1:
                break
            time.sleep(0.05)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        exited = time.monotonic() - t0
        while any(run_processes(pid) for pid in pids.values()) and time.monotonic() - t0 < 10:
            time.sleep(0.05)
        stopped = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert exited < 5.0 and stopped < 5.0, (exited, stopped)
    finished = sorted(p.parent.name for p in (out / "runs").glob("*/run.json"))
    assert 1 <= len(finished) < len(NAMES), finished
    for d in (out / "runs").iterdir():  # nothing half-written: a run's directory is complete or absent
        assert (d / "run.json").is_file() and (d / "metrics.json").is_file(), d

    proc2 = run_cli("sweep", path, "--out", str(out), "--no-plots", "--cluster", cluster.address, "--resume",
                    timeout=SWEEP_TIMEOUT_S)
    assert proc2.returncode == 0, proc2.stderr
    table = json.loads((out / "table.json").read_text())
    missing = sorted(set(NAMES) - set(finished))
    assert table["wall"]["skipped"] == len(finished)
    assert sorted(table["wall"]["per_run_s"]) == missing  # only the missing runs ran
    assert f"{len(finished)} already finished (--resume), {len(missing)} to run" in proc2.stderr
    assert_rows_equal(rows(table), rows(local))
