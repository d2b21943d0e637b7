"""The single-node verbs (router, plant, agent, recorder) as separate commands, as on several hosts."""

from __future__ import annotations

import pytest

from conftest import PAPER, read_metrics, run_cli
from bus.zconfig import free_port
from nodeprocs import NodeProcs

pytestmark = pytest.mark.integration


def test_separate_node_commands_equal_the_launcher(tmp_path):
    scenario = str(PAPER / "grouping-2x2-mobile.toml")
    ep = f"tcp/127.0.0.1:{free_port()}"
    common = ["--connect", ep, "--run-id", "verbs", "--deadline", "60"]
    nodes = NodeProcs(tmp_path / "nodes.log")
    try:
        router = nodes.start("router", "--listen", ep, "--run-id", "verbs", "--deadline", "60")
        others = [nodes.start("agent", scenario, *common, "--id", "0", "--id", "1"),
                  nodes.start("recorder", *common, "-o", str(tmp_path / "run.mcap")),
                  nodes.start("agent", scenario, *common, "--id", "2", "--id", "3")]
        plant = nodes.start("plant", scenario, *common, "--out", str(tmp_path / "plant"), "--with-recorder")
        assert plant.wait(timeout=60) == 0, nodes.log()
        assert nodes.wait_all(others, timeout_s=20) == [0, 0, 0]
    finally:
        nodes.stop_all()
    assert router.returncode is not None
    ref = run_cli("run", scenario, "--out", str(tmp_path / "ref"), "--quiet", "--no-plots", "--inprocess")
    assert ref.returncode == 0
    got = read_metrics(tmp_path / "plant")
    assert got["dropped_agents"] == {}, (tmp_path / "nodes.log").read_text()
    assert got["wall_s"]["sim"] > 0 and got["wall_s"]["startup"] >= 0
    assert got["series"] == read_metrics(tmp_path / "ref")["series"]
    assert (tmp_path / "run.mcap").stat().st_size > 0


def test_node_verbs_reject_bad_input():
    assert run_cli("agent", str(PAPER / "grouping-2x2-mobile.toml"), "--id", "9", timeout=30).returncode == 2
    assert run_cli("router", "--listen", "nonsense", timeout=30).returncode == 2
    assert run_cli("plant", str(PAPER / "grouping-2x2-mobile.toml"), "--run-id", "bad/id", timeout=30).returncode == 2
