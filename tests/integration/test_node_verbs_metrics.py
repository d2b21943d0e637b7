"""The node verbs write the metrics.json ``diffmas run`` writes: one builder
(:func:`diffmas.report.metrics.metrics_json`) behind both, over real processes.

An obstacle scenario with beacon loss, so every part of metrics.json is exercised:
the lossy radio's ``comm``, the ground-truth ``obstacles`` and their ``cost`` against
the obstacle-free twin (which the plant verb once left out).
"""

from __future__ import annotations

import pytest

from diffmas.bus.zconfig import free_port
from harness.nodeprocs import NodeProcs, start_split_run
from tests.helpers import ROOT, read_metrics, run_cli

pytestmark = pytest.mark.integration

SCENARIO = str(ROOT / "scenarios" / "obstacles" / "static-three.toml")
SETS = ("--set", "duration=1.2", "--set", "comm.loss.model=bernoulli", "--set", "comm.loss.p=0.3")
PER_PROCESS = ("wall_s", "agent_processes")
"""What depends on how the run was hosted, not on what it computed."""


def test_node_verbs_write_the_metrics_of_diffmas_run(tmp_path):
    nodes = NodeProcs(tmp_path / "nodes.log")
    try:
        run = start_split_run(nodes, SCENARIO, SETS, endpoint=f"tcp/127.0.0.1:{free_port()}", run_id="mj",
                              out=tmp_path / "plant", agent_groups=(tuple(range(8)), tuple(range(8, 16))),
                              deadline_s=120)
        assert run.statuses(timeout_s=150) == [0, 0, 0], nodes.log()
    finally:
        nodes.stop_all()
    ref = run_cli("run", SCENARIO, *SETS, "--out", str(tmp_path / "run"), "--quiet", "--no-plots", timeout=240)
    assert ref.returncode == 0, ref.stderr
    verbs, launched = read_metrics(tmp_path / "plant"), read_metrics(tmp_path / "run")
    assert verbs["comm"]["dropped"] > 0 and verbs["comm"]["drop_ratio"] > 0.2  # the loss was in force
    assert verbs["obstacles"]["frames"] > 0 and "cost" in verbs["obstacles"]
    assert verbs["wall_s"]["sim"] > 0 and launched["agent_processes"] > 0
    for m in (verbs, launched):
        for k in PER_PROCESS:
            m.pop(k)
    assert sorted(verbs) == sorted(launched)
    assert [k for k in verbs if verbs[k] != launched[k]] == []
