"""Every obstacle scenario over real processes on loopback, recorded, over 5 seeds:
0 collisions and min_clearance > 0; the recording gives the same obstacle metrics
(``diffmas analyze``) and carries the obstacles for Foxglove; without avoidance the
vessel does hit robots.

Cost: 16 real runs of a 4x4 swarm for 3 s of simulated time (65 ticks each), a
scenario's five two at a time; the obstacle-free twin (an in-process run) only for seed 0.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from mcap.reader import make_reader

from diffmas.report.analysis import analyze
from diffmas.report.metrics import obstacle_metrics
from diffmas.scenario.root import load_scenario
from tests.helpers import ROOT, read_metrics, run_cli
from tests.runcache import inprocess

pytestmark = pytest.mark.integration

OBST = ROOT / "scenarios" / "obstacles"
SCENARIOS = sorted(OBST.glob("*.toml"))
SEEDS = range(5)


def _rid(path: Path, seed: int) -> str:
    return f"obst-{path.stem}-{seed}-{os.getpid()}"


def _run(path: Path, out: Path, seed: int, *sets: str) -> dict:
    args = ["run", str(path), "--out", str(out), "--seed", str(seed), "--quiet", "--no-plots",
            "--run-id", _rid(path, seed)]
    for s in sets:
        args += ["--set", s]
    proc = run_cli(*args, timeout=180)
    assert proc.returncode == 0, proc.stderr
    return read_metrics(out)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_obstacle_scenario_over_processes_recorded_five_seeds(path, tmp_path):
    # Two runs at a time, as `diffmas sweep` runs them: a lockstep run leaves a core idle
    # while its plant steps and its agents wait, so the pair takes little more than one.
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = {seed: pool.submit(_run, path, tmp_path / f"seed{seed}", seed,
                                  *(() if seed == 0 else ("avoidance.twin=false",)))
                for seed in SEEDS}
    for seed in SEEDS:
        out = tmp_path / f"seed{seed}"
        m = runs[seed].result()
        o = m["obstacles"]
        assert m["agent_processes"] == 16
        assert o["collisions"] == 0 and o["robot_collisions"] == 0, (path.stem, seed, o)
        assert o["min_clearance"] > 0.0 and o["min_robot_distance"] > 0.03, (path.stem, seed, o)
        assert o["frames"] == 66
        # the recording alone gives the same obstacle metrics
        again, _ = analyze(out / "run.mcap")
        assert again["obstacles"] == o
        if seed == 0:
            # the multi-process run equals the in-process run of the same scenario
            mem = inprocess(load_scenario(path, seed=seed))  # shared with test_obstacles_inprocess
            assert mem.P == pytest.approx(m["series"]["P"], abs=1e-9, rel=0)
            assert obstacle_metrics(mem) == {k: v for k, v in o.items() if k != "cost"}
            assert set(o["cost"]["percent_of_twin"]) == {"P_max", "t_max", "P_final", "P_integ"}
            topics = _topics(out / "run.mcap")
            assert topics[f"diffmas/{_rid(path, seed)}/plant/obstacles"] == 66
            if path.stem == "mixed":  # the analyze verb: same metrics, and the obstacle plots
                proc = run_cli("analyze", str(out / "run.mcap"), "--out", str(out / "analysis"), "--quiet",
                               timeout=120)
                assert proc.returncode == 0, proc.stderr
                assert read_metrics(out / "analysis")["obstacles"] == o
                assert all((out / "analysis" / f"{n}.png").stat().st_size > 10_000
                           for n in ("fractional", "danger", "obstacles"))
            scene = _obstacle_scenes(out / "run.mcap")
            assert len(scene) == 66 and all(len(lines) == len(path.read_text().split("[[obstacles]]")) - 1
                                            for lines in scene)


def test_without_avoidance_the_vessel_collides_over_processes(tmp_path):
    m = _run(OBST / "vessel-crossing.toml", tmp_path / "off", 0, "avoidance.enabled=false", "avoidance.twin=false")
    assert m["obstacles"]["collisions"] > 0 and m["obstacles"]["min_clearance"] < 0.0


def _topics(path: Path) -> dict[str, int]:
    """Messages per topic; the obstacle frames' channel must carry its schema."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    for ch in summary.channels.values():
        if ch.topic.endswith("/plant/obstacles"):
            assert summary.schemas[ch.schema_id].name == "diffmas.ObstacleFrame"
    return {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}


def _obstacle_scenes(path: Path) -> list[list[dict]]:
    """The line lists of every ``obstacles`` entity in foxglove/scene."""
    out = []
    with open(path, "rb") as f:
        for _, _channel, message in make_reader(f).iter_messages(topics=["foxglove/scene"]):
            for e in json.loads(message.data)["entities"]:
                if e["id"] == "obstacles":
                    out.append(e["lines"])
    return out
