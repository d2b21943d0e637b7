"""The single-node verbs (router, plant, agent, recorder) as separate commands, as on several hosts."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import PAPER, ROOT, read_metrics, run_cli
from bus.zconfig import free_port

pytestmark = pytest.mark.integration


def _start(log, *args: str) -> subprocess.Popen[str]:
    """Start a node command; its output goes to ``log`` (a pipe nobody reads could fill up)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "diffmas", *args], env=env, text=True,
                            stdout=log, stderr=subprocess.STDOUT)


def test_separate_node_commands_equal_the_launcher(tmp_path):
    scenario = str(PAPER / "grouping-2x2-mobile.toml")
    ep = f"tcp/127.0.0.1:{free_port()}"
    common = ["--connect", ep, "--run-id", "verbs", "--deadline", "60"]
    log = open(tmp_path / "nodes.log", "w")
    procs = [_start(log, "router", "--listen", ep, "--run-id", "verbs", "--deadline", "60")]
    try:
        procs.append(_start(log, "agent", scenario, *common, "--id", "0", "--id", "1"))
        procs.append(_start(log, "recorder", *common, "-o", str(tmp_path / "run.mcap")))
        procs.append(_start(log, "agent", scenario, *common, "--id", "2", "--id", "3"))
        plant = _start(log, "plant", scenario, *common, "--out", str(tmp_path / "plant"), "--with-recorder")
        procs.append(plant)
        assert plant.wait(timeout=60) == 0, (tmp_path / "nodes.log").read_text()
        for p in procs[1:4]:
            assert p.wait(timeout=20) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        log.close()
    assert procs[0].returncode is not None
    ref = run_cli("run", scenario, "--out", str(tmp_path / "ref"), "--quiet", "--no-plots", "--inprocess")
    assert ref.returncode == 0
    got = read_metrics(tmp_path / "plant")
    assert got["dropped_agents"] == {}, (tmp_path / "nodes.log").read_text()
    assert got["series"] == read_metrics(tmp_path / "ref")["series"]
    assert (tmp_path / "run.mcap").stat().st_size > 0


def test_node_verbs_reject_bad_input():
    assert run_cli("agent", str(PAPER / "grouping-2x2-mobile.toml"), "--id", "9", timeout=30).returncode == 2
    assert run_cli("router", "--listen", "nonsense", timeout=30).returncode == 2
    assert run_cli("plant", str(PAPER / "grouping-2x2-mobile.toml"), "--run-id", "bad/id", timeout=30).returncode == 2
