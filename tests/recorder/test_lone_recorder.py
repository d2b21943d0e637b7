"""A recorder started alone (``diffmas recorder``: no scenario given) stores the plant's resolved
scenario in its file's metadata, so ``info``, ``analyze`` and ``openloop`` work on it (in-memory bus)."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from diffmas.bus.keys import Keys
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.cli.main import main as cli
from diffmas.cli.openloop import openloop
from diffmas.recorder.node import RecorderNode
from diffmas.recorder.reader import open_recording
from diffmas.report.analysis import analyze
from diffmas.report.metrics import metrics_json
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.runs.request import run_spec
from diffmas.scenario.root import load_scenario, scenario_to_dict

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper"


def test_a_lone_recorder_stores_the_plants_resolved_scenario(tmp_path, capsys):
    s = load_scenario(PAPER / "grouping-2x2-mobile.toml", ["duration=2.0", "agents.kp=3.5"], seed=7)
    keys = Keys("lone")
    hub = MemoryHub()
    path = tmp_path / "lone.mcap"
    rec = RecorderNode(MemoryBus(hub), keys, path, {"run_id": "lone"}, finish_on="done")  # as `diffmas recorder`
    spec = run_spec(s)
    result = run_inprocess(assemble(s), "lone", hub=hub, install_plant=lambda plant: setattr(plant, "spec", spec))
    rec.poll()
    assert rec.finished
    rec.close()

    meta = open_recording(path).run_meta
    assert meta["scenario"] == json.loads(json.dumps(scenario_to_dict(s))) and meta["seed"] == 7
    assert meta["run_id"] == "lone" and meta["scenario_from"] == "plant" and meta["host"] == spec.host
    assert meta["versions"]["mcap"] == spec.versions["mcap"]
    with open(path, "rb") as f:  # published at the start and again just before Done (for late joiners)
        times = [m.publish_time for _, _, m in make_reader(f).iter_messages(topics=[keys.scenario])]
    assert times == [0, round(2.0 * 1e9)]

    metrics, _ = analyze(path)
    assert metrics.pop("complete") is True
    want = metrics_json(result, s, agent_processes=0, wall={})
    assert json.dumps(metrics, sort_keys=True) == json.dumps(json.loads(json.dumps(want)), sort_keys=True)
    assert openloop(str(path), []).differing == 0
    assert cli(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["scenario"] == "grouping-2x2-mobile" and info["seed"] == 7
