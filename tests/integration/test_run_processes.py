"""`diffmas run` over real processes and Zenoh on loopback (each test bounded in time).

The launcher picks a free loopback port per run and a run id per process, gates on
liveliness tokens (no sleeps) and leaves no child behind.
"""

from __future__ import annotations

import json

import pytest

from diffmas.scenario.root import load_scenario
from tests.helpers import PAPER, assert_equals_oracle, oracle_config, read_metrics, run_cli
from tests.runcache import oracle_run

pytestmark = pytest.mark.integration

WALL = ("wall_s", "resolved_scenario", "agent_processes")


def _run(tmp_path, name, *extra, scenario=None):
    out = tmp_path / name
    proc = run_cli("run", str(scenario or PAPER / "grouping-4x4-mobile.toml"), "--out", str(out), "--quiet", *extra)
    assert proc.returncode == 0, proc.stderr
    return read_metrics(out), out


def _strip(m):
    return {k: v for k, v in m.items() if k not in WALL}


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """One `diffmas run grouping-4x4-mobile.toml` over processes, as the README's quick
    start runs it; the tests below each assert their own thing on it."""
    return _run(tmp_path_factory.mktemp("plain"), "m")


def test_4x4_mobile_uses_16_processes_and_matches_oracle(plain):
    m, out = plain
    assert m["agent_processes"] == 16 and m["n_agents"] == 16 and m["mobile"] is True
    s = load_scenario(PAPER / "grouping-4x4-mobile.toml")
    assert_equals_oracle(m, oracle_run(oracle_config(s)), s.plant.dt)
    for k in ("scenario", "seed", "t_max", "series", "trajectories", "comm", "wall_s"):
        assert k in m
    assert set(m["wall_s"]) >= {"total", "startup", "sim"}
    assert len(m["series"]["t"]) == 2501 and len(m["trajectories"]) == 16
    assert m["comm"]["transmitted"] == m["comm"]["sent"] == 16 * 23
    assert m["comm"]["delivered"] == 16 * 15 * 23 and m["comm"]["dropped"] == 0
    for f in ("run.mcap", "pollution.png", "trajectories.png"):
        assert (out / f).stat().st_size > 0


def test_set_overrides_over_processes_match_oracle(tmp_path):
    sets = ["plant.sources=[{position=[0.3,0.6], rate=15.0, decay=0.5}]", "plant.diffusivity=0.015", "duration=3.0",
            "agents.grid=3", "agents.spray_gain=36.0"]
    args = [a for s in sets for a in ("--set", s)]
    m, _ = _run(tmp_path, "s", *args)
    s = load_scenario(PAPER / "grouping-4x4-mobile.toml", sets)
    assert m["agent_processes"] == 9
    assert_equals_oracle(m, oracle_run(oracle_config(s)), s.plant.dt)


def test_processes_equal_inprocess_to_1e9(plain, tmp_path):
    a, _ = plain
    b, _ = _run(tmp_path, "b", "--inprocess")
    assert len(a["series"]["P"]) == len(b["series"]["P"])
    assert max(abs(x - y) for x, y in zip(a["series"]["P"], b["series"]["P"])) <= 1e-9
    assert b["agent_processes"] == 1


def test_repeat_and_shuffled_start_give_identical_metrics(plain, tmp_path):
    a, _ = plain
    b, _ = _run(tmp_path, "b")
    c, _ = _run(tmp_path, "c", "--shuffle-start", "7")
    assert json.dumps(_strip(a), sort_keys=True) == json.dumps(_strip(b), sort_keys=True)
    assert json.dumps(_strip(a), sort_keys=True) == json.dumps(_strip(c), sort_keys=True)


def test_agents_hosted_several_per_process_give_identical_metrics(plain, tmp_path):
    """``--agents-per-process``: 16 robots in 3 processes (6, 6, 4; shuffled start) and in
    one; every robot keeps its own node and keys, so every metric is the same."""
    a, _ = plain
    for k, processes, extra in ((6, 3, ("--shuffle-start", "3")), (16, 1, ())):
        b, out = _run(tmp_path, f"k{k}", "--agents-per-process", str(k), *extra)
        assert b["agent_processes"] == processes
        assert json.dumps(_strip(a), sort_keys=True) == json.dumps(_strip(b), sort_keys=True)
        assert (out / "run.mcap").stat().st_size > 0


@pytest.mark.timeout(600)  # nine process runs: longer than the default under load
def test_every_paper_scenario_runs_and_mobile_beats_static(plain, tmp_path):
    final = {"4x4-mobile": plain[0]["P_final"]}  # the module's run of grouping-4x4-mobile
    for path in sorted(PAPER.glob("grouping-*x*-*.toml")):
        if path.stem.removeprefix("grouping-") not in final:
            m, _ = _run(tmp_path, path.stem, "--no-plots", scenario=path)
            final[path.stem.removeprefix("grouping-")] = m["P_final"]
    assert len(final) == 9
    for n in ("2x2", "3x3", "4x4", "9x9"):
        assert final[f"{n}-mobile"] < final[f"{n}-static"], n
    assert final["1x1-static"] == max(final.values())
