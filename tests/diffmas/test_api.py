"""The Python API (docs/python.md): what a notebook calls equals what the CLI does."""

from __future__ import annotations

import threading

import pytest

import diffmas
from tests.helpers import PAPER, comparable, read_metrics, run_cli

TWO = PAPER / "grouping-2x2-mobile.toml"
SHORT = ("duration=1.0",)


def test_a_bad_key_raises_scenario_error_naming_it():
    with pytest.raises(diffmas.ScenarioError) as info:
        diffmas.load_scenario(TWO, set=["agents.kpp=4"])
    assert isinstance(info.value, ValueError)
    assert info.value.key == "agents.kpp" and "agents.kp" in str(info.value)  # the nearest key suggested
    with pytest.raises(diffmas.ScenarioError) as info:
        diffmas.run(TWO, set=["plant.dt=-1"], inprocess=True)
    assert str(info.value).startswith("--set: plant.dt = -1: must be > 0"), str(info.value)


def test_a_scenario_from_text_or_a_dict_equals_the_file():
    s = diffmas.load_scenario(TWO)
    assert diffmas.load_scenario(TWO.read_text()) == s
    from diffmas.scenario.root import scenario_to_dict

    assert diffmas.load_scenario(scenario_to_dict(s)) == s
    assert diffmas.load_scenario(TWO, seed=7).seed == 7


@pytest.mark.integration
def test_the_api_run_equals_the_cli_over_processes_and_in_process(tmp_path):
    cli = tmp_path / "cli"
    r = run_cli("run", str(TWO), "--set", SHORT[0], "--out", str(cli), "--no-plots", "--quiet")
    assert r.returncode == 0, r.stderr
    want = comparable(read_metrics(cli), "agent_processes")
    got = diffmas.run(TWO, set=SHORT, out=tmp_path / "api")
    assert comparable(got.metrics, "agent_processes") == want
    assert got.recording is not None and got.out == tmp_path / "api"
    assert got.P_final == want["P_final"] and got.t.shape == got.P.shape and got.positions.shape[0] == 4
    assert got.spray is not None and got.spray.shape[0] == 4
    here = diffmas.run(TWO, set=SHORT, inprocess=True)  # twice in a row in one process, one in process
    assert here.out is None and here.recording is None
    assert comparable(here.metrics, "agent_processes") == want


@pytest.mark.integration
def test_the_api_runs_in_a_process_with_threads(tmp_path):
    stop = threading.Event()
    threads = [threading.Thread(target=stop.wait, daemon=True) for _ in range(3)]
    for t in threads:
        t.start()
    try:
        res = diffmas.run(TWO, set=SHORT, record=False)
        assert res.P_final > 0 and res.recording is None
    finally:
        stop.set()


def test_a_bare_import_loads_nothing_heavy():
    import subprocess
    import sys

    code = ("import sys, diffmas; assert 'run' in dir(diffmas); "
            "print(sorted(m for m in ('zenoh', 'scipy', 'matplotlib', 'numpy', 'mcap', 'pandas') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_public_names_are_the_contract():
    assert diffmas.__all__ == sorted(["load_scenario", "run", "sweep", "RunResult", "SweepResult", "RunError",
                                      "Scenario", "ScenarioError", "Recording"])
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        diffmas.nosuch  # noqa: B018


def test_every_public_name_resolves_to_its_module():
    from diffmas import _PUBLIC

    assert sorted(_PUBLIC) == sorted(diffmas.__all__)
    for name, module in _PUBLIC.items():
        assert getattr(diffmas, name).__module__ == module, name


def test_a_controller_fault_in_process_raises_run_error():
    faulty = '[{ids=[2], controller="tests.integration.faulty_controllers:make", controller_params={how="raise", tick=2}}]'
    with pytest.raises(diffmas.RunError, match="controller fault stopped the run at t = 0.8 s"):
        diffmas.run(TWO, set=["duration=1.4", f"agents.overrides={faulty}"], inprocess=True)


@pytest.mark.integration
def test_the_api_sweep_equals_the_cli(tmp_path):
    from tests.diffmas.small_sweep import small

    spec = small(tmp_path)
    r = run_cli("sweep", spec, "--out", str(tmp_path / "cli"), "--no-plots", "--quiet", "--jobs", "2", timeout=300)
    assert r.returncode == 0, r.stderr
    got = diffmas.sweep(spec, out=tmp_path / "api", jobs=2)
    import json

    def steady(table: dict) -> dict:  # all but wall times
        rows = {k: {f: v for f, v in row.items() if f != "wall_s"} for k, row in table["rows"].items()}
        return {k: v for k, v in table.items() if k != "wall"} | {"rows": rows}

    want = json.loads((tmp_path / "cli" / "table.json").read_text())
    assert got.out == tmp_path / "api" and steady(got.table) == steady(want)
    runs = got.runs
    assert len(runs) == 3 and set(runs["label"]) == {"1x1 static", "2x2 static", "2x2 mobile"}
    with pytest.raises(diffmas.ScenarioError):
        diffmas.sweep(tmp_path / "nosuch.toml", out=tmp_path / "bad")
