"""Bring your own controller, over real processes: mixed swarms, external agents, bad input.

Every run is ``diffmas run`` in a child process bounded in time; external agents are
started by the test and ended by their pid.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.helpers import PAPER, ROOT, comparable, read_metrics, run_cli
from tests.integration.external_run import External

pytestmark = pytest.mark.integration

MIXED = ROOT / "scenarios" / "examples" / "mixed-4x4.toml"
TWO = PAPER / "grouping-2x2-mobile.toml"
STANDALONE = ROOT / "examples" / "agents" / "standalone_agent.py"
ROGUE = ROOT / "tests" / "integration" / "rogue_agent.py"
FAULTY = "tests.integration.faulty_controllers"
SHORT = ("--set", "duration=2.0")
LOSSY = ("--set", 'comm.loss.model="bernoulli"', "--set", "comm.loss.p=0.3", "--set", "comm.latency=0.2")


def _run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return run_cli("run", *args, "--no-plots", "--quiet", timeout=timeout)


def _p(out: Path) -> np.ndarray:
    return np.array(read_metrics(out)["series"]["P"])


def _close(got: np.ndarray, want: np.ndarray) -> None:
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_a_mixed_swarm_over_processes_equals_its_inprocess_run_and_repeats(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    # b: shuffled start and three robots' controllers per agent process (each its own object).
    for out, extra in ((a, ()), (b, ("--shuffle-start", "7", "--agents-per-process", "3")), (c, ("--inprocess",))):
        r = _run(str(MIXED), *SHORT, "--out", str(out), *extra)
        assert r.returncode == 0, r.stderr
    _close(_p(a), _p(c))
    assert comparable(read_metrics(a))["series"] == comparable(read_metrics(b))["series"]
    assert read_metrics(a)["trajectories"] == read_metrics(b)["trajectories"]
    # The three controllers really differ: the holders stay at their start.
    traj = read_metrics(a)["trajectories"]
    hold = np.array(traj["3"])[:, 1:]
    cvt = np.array(traj["1"])[:, 1:]
    assert np.ptp(hold, axis=0).max() < 1e-9 < np.ptp(cvt, axis=0).max()


@pytest.mark.parametrize("extra", [(), LOSSY], ids=["ideal", "lossy"])
def test_standalone_agents_outside_equal_the_builtin_run(tmp_path, extra):
    ref = tmp_path / "ref"
    r = _run(str(TWO), *SHORT, *extra, "--inprocess", "--out", str(ref))
    assert r.returncode == 0, r.stderr
    ext = External(tmp_path, str(TWO), *SHORT, *extra, "--external", "1", "--external", "3")
    try:
        for agent in (1, 3):  # one after the other: each is connected before the next starts
            ext.started(ext.start(STANDALONE, agent), "connected to")
        code, err = ext.wait()
        assert code == 0, err
        for p in ext.agents:
            assert p.wait(timeout=30) == 0, ext.output(p)[1]
    finally:
        ext.close()
    _close(_p(ext.out), _p(ref))
    assert (ext.out / "run.mcap").stat().st_size > 0


def test_an_external_agent_that_misbehaves_is_refused_and_never_corrupts_the_run(tmp_path):
    ref = tmp_path / "ref"
    assert _run(str(TWO), *SHORT, "--inprocess", "--out", str(ref)).returncode == 0
    ext = External(tmp_path, str(TWO), *SHORT, "--external", "1")
    try:
        rogue = ext.start(ROGUE, 1)
        code, err = ext.wait()
        assert code == 0, err
        assert rogue.wait(timeout=30) == 0, ext.output(rogue)[1]
        out = ext.output(rogue)[0]
    finally:
        ext.close()
    assert "REFUSED agent 1 speaks protocol version 99; this plant speaks protocol version 2" in out
    m = read_metrics(ext.out)
    plant = m["rejected"]["plant/0"]["by_kind"]
    assert plant.get("agent/*/hello", 0) >= 2 and plant.get("agent/*/cmd", 0) >= 1, plant
    _close(_p(ext.out), _p(ref))


def test_an_agent_of_another_version_never_joins_and_the_wait_names_it(tmp_path):
    ext = External(tmp_path, str(TWO), *SHORT, "--external", "2", "--external-timeout", "6")
    try:
        ext.start(ROGUE, 2, "--only-wrong-version")
        code, err = ext.wait(timeout=120)
    finally:
        ext.close()
    assert code == 1, err
    assert "external agent(s) 2 did not join" in err and "protocol version 99" in err, err


def _bad(tmp_path: Path, *args: str) -> str:
    out = tmp_path / "out"
    r = run_cli("run", str(TWO), *args, "--out", str(out), "--no-plots", timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert not out.exists(), "nothing may be started or written for bad input"
    return r.stderr


def test_a_controller_that_does_not_import_is_bad_input(tmp_path):
    err = _bad(tmp_path, "--set", 'agents.controller="nosuch.module:make"')
    assert "agents.controller" in err and "nosuch.module:make" in err and "ModuleNotFoundError" in err, err


def test_a_controller_that_cannot_be_called_is_bad_input(tmp_path):
    err = _bad(tmp_path, "--set", f'agents.overrides=[{{ids=[2], controller="{FAULTY}:NOT_CALLABLE"}}]')
    assert "agents.overrides[0].controller" in err and "not callable" in err, err
    err = _bad(tmp_path, "--set", f'agents.controller="{FAULTY}:broken"')
    assert "agents.controller" in err and "RuntimeError" in err and "fails on purpose" in err, err


@pytest.mark.parametrize("how, says", [
    ("raise", "raised ZeroDivisionError: the controller divided by zero on purpose"),
    ("nan", "non-finite accel (nan, 0.0)"),
    ("negative", "spray -2.5"),
    ("type", "returned a dict, not an Action"),
])
def test_a_failing_controller_stops_the_run_naming_robot_tick_and_time(tmp_path, how, says):
    out = tmp_path / "out"
    faulty = f'[{{ids=[2], controller="{FAULTY}:make", controller_params={{how="{how}", tick=2}}}}]'
    r = run_cli("run", str(TWO), "--set", "duration=1.4", "--set", f"agents.overrides={faulty}",
                "--out", str(out), "--no-plots", "--quiet", timeout=120)
    assert r.returncode == 1, r.stderr
    # tick 2 is at start_time + 2 control periods = 0.4 + 0.4 s
    assert "robot 2, tick 2 (t = 0.8 s)" in r.stderr and says in r.stderr, r.stderr
    assert "diffmas run: robot 2 dropped at tick 2 (t = 0.800 s): controller fault: " in r.stderr, r.stderr
    last = r.stderr.rstrip().splitlines()[-1]
    assert last.startswith("diffmas run: failed: a controller fault stopped the run at t = 0.8 s: ") and says in last, last
    info = run_cli("info", str(out / "run.mcap"), timeout=60)
    assert info.returncode == 0, info.stderr  # the recording was finalised


def test_a_controller_slower_than_the_barrier_is_dropped_and_named(tmp_path):
    out = tmp_path / "out"
    slow = f'[{{ids=[1], controller="{FAULTY}:make", controller_params={{how="slow", tick=1, sleep=3.0}}}}]'
    r = run_cli("run", str(TWO), "--set", "duration=1.4", "--set", "clock.barrier_timeout=1.0", "--set",
                f"agents.overrides={slow}", "--out", str(out), "--no-plots", "--quiet", timeout=120)
    assert r.returncode == 0, r.stderr
    died = read_metrics(out)["faults"]["died"]
    assert [(d["agent"], d["why"]) for d in died] == [(1, "barrier timeout")], died
    tick = died[0]["tick"]
    assert f"diffmas run: robot 1 dropped at tick {tick} (t = {died[0]['t']:.3f} s): barrier timeout" in r.stderr, r.stderr
    assert r.stderr.rstrip().splitlines()[-1] == f"diffmas run: done with faults: robot 1 dropped at tick {tick} " \
        "(barrier timeout)", r.stderr


def test_schemas_writes_a_json_schema_for_every_message(tmp_path):
    import jsonschema

    from diffmas.bus import codec
    from diffmas.bus.messages import ALL_TYPES, PROTOCOL_VERSION, Hello

    r = run_cli("schemas", "--out", str(tmp_path / "s"), timeout=60)
    assert r.returncode == 0, r.stderr
    index = json.loads((tmp_path / "s" / "index.json").read_text())
    assert index["protocol"] == PROTOCOL_VERSION and set(index["types"]) == {c.__name__ for c in ALL_TYPES}
    schema: dict[str, Any] = json.loads((tmp_path / "s" / "Hello.json").read_text())
    jsonschema.validate(json.loads(codec.encode(Hello(agent=3, protocol=1))), schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"agent": -1, "protocol": 1}, schema)
