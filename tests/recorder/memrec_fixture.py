"""A recording made in-process (the closed loop over the in-memory bus, with the recorder).

A module of its own (not a conftest.py): tests import its fixture by name.
Test modules import the fixture: `from memrec_fixture import memrec`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.recorder.messages import RunInfo
from diffmas.recorder.node import RecorderNode
from diffmas.report.metrics import metrics_json
from diffmas.runs.assembly import assemble
from diffmas.runs.collector import RunResult
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario, scenario_to_dict

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper"


@dataclass
class MemoryRecording:
    path: Path
    result: RunResult
    metrics: dict[str, Any]
    keys: Keys
    n_agents: int


def record_inprocess(path: Path, scenario: Path, sets: list[str], run_id: str = "mem") -> MemoryRecording:
    s = load_scenario(scenario, sets)
    a = assemble(s)
    keys = Keys(run_id)
    hub = MemoryHub()
    meta = {"scenario": scenario_to_dict(s), "seed": s.seed, "run_id": run_id}
    rec = RecorderNode(MemoryBus(hub), keys, path, meta, finish_on="runinfo", chunk_size=32 * 1024)
    result = run_inprocess(a, run_id, hub=hub)
    wall = {"startup": 0.5, "sim": 1.25, "total": 1.75}
    MemoryBus(hub).publish(keys.diag("run"), codec.encode(RunInfo(agent_processes=1, wall=wall)))
    hub.run()
    rec.poll()
    assert rec.finished
    rec.close()
    metrics = metrics_json(result, s, agent_processes=1, wall=wall)
    return MemoryRecording(path, result, metrics, keys, a.n_agents)


@pytest.fixture(scope="session")
def memrec(tmp_path_factory: pytest.TempPathFactory) -> MemoryRecording:
    path = tmp_path_factory.mktemp("memrec") / "run.mcap"
    return record_inprocess(path, PAPER / "grouping-2x2-mobile.toml", ["duration=2.0"])
