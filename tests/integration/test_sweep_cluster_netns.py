"""`diffmas sweep --cluster` across hosts: Linux network namespaces joined only by veth pairs.

The scheduler and the sweep's client run in one namespace, one `dask worker` in each of
two more (harness/netns.py); workers and scheduler reach each other only at their veth
addresses on a private /24, while every run keeps to its worker's own loopback. The
reduced paper sweep's table rows equal the local sweep's to 1e-9, both hosts ran runs,
and every output came back to the client's namespace over Dask.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

from harness import netns
from harness.daskprocs import DaskProcs
from harness.sweepfiles import NAMES, assert_rows_equal, reduced, rows
from tests.helpers import ROOT, run_cli

pytest.importorskip("distributed", reason="dask[distributed] is not installed (the test extra has it)")

pytestmark = pytest.mark.integration

ROLES = ("sched", "host-a", "host-b")
PORT = 8786


@pytest.fixture
def lan():
    with netns.lan_for_test(ROLES, subnet="10.78.0.0/24") as lan:
        yield lan


@pytest.fixture
def cluster(lan, tmp_path):
    """Started after (so ended before) the namespaces."""
    procs = DaskProcs(tmp_path / "dask")
    try:
        procs.scheduler(lan.addresses["sched"], PORT, wrap=lan.where("sched"))
        for role in ROLES[1:]:
            procs.worker(role, lan.addresses[role], wrap=lan.where(role))
        procs.wait_workers(2, wrap=lan.where("sched"))
        yield procs
    finally:
        procs.stop()


def test_sweep_on_workers_in_two_namespaces_equals_the_local_sweep(lan, cluster, tmp_path):
    path = reduced(tmp_path)
    out = tmp_path / "cluster"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    argv = [sys.executable, "-m", "diffmas", "sweep", path, "--out", str(out), "--no-plots",
            "--cluster", cluster.address]
    proc = subprocess.run(lan.exec_argv("sched", argv), capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr + cluster.log()
    table = json.loads((out / "table.json").read_text())
    hosts = {lan.addresses[r] for r in ROLES[1:]}
    used = {w.split("//")[1].rsplit(":", 1)[0] for w in table["wall"]["workers"]}
    assert used == hosts, (used, hosts)  # both hosts ran runs

    local = run_cli("sweep", path, "--out", str(tmp_path / "local"), "--no-plots", "--quiet", timeout=300)
    assert local.returncode == 0, local.stderr
    assert_rows_equal(rows(table), rows(json.loads((tmp_path / "local" / "table.json").read_text())))
    with open(out / "runs.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert [r["run"] for r in got] == NAMES
    for r in got:
        assert r["worker"].split("//")[1].rsplit(":", 1)[0] in hosts
        m = json.loads((out / "runs" / r["run"] / "metrics.json").read_text())
        assert float(r["P_final"]) == m["P_final"]
        assert (out / "runs" / r["run"] / "run.mcap").stat().st_size > 1000
