"""Outside agents that break the handshake or the tick's rules, over real processes: how
each run ends, within which time and saying what.

- refused at Hello (another protocol version) but declaring ``ready`` anyway: never
  counted; the run exits 1 after ``--external-timeout`` naming robot, router, run id, why;
- ``ready`` with no Hello at all: the same, "declared ready without a Hello";
- every command's ``t`` off its tick's by 1 ns: each refused and told, the robot dropped
  by the barrier timeout, the run ends "done with faults".
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.helpers import PAPER, ROOT, read_metrics
from tests.integration.external_run import External

pytestmark = pytest.mark.integration

TWO = PAPER / "grouping-2x2-mobile.toml"
ROGUE = ROOT / "tests" / "integration" / "rogue_agent.py"
SHORT = ("--set", "duration=2.0")
WAIT_S = 6.0
"""The runs' ``--external-timeout`` (wall s)."""


def _never_joins(tmp_path: Path, mode: str) -> tuple[str, External, float]:
    """Run with robot 2 external and played by the rogue in ``mode``; the run's stderr and
    its wall time from the rogue's start to the run's exit (it must exit 1)."""
    ext = External(tmp_path, str(TWO), *SHORT, "--external", "2", "--external-timeout", str(WAIT_S))
    try:
        began = time.monotonic()
        rogue = ext.start(ROGUE, 2, mode)
        code, err = ext.wait(timeout=120)
        took = time.monotonic() - began
        out = ext.output(rogue)[0]
    finally:
        ext.close()
    assert code == 1, err
    assert "TOKENS UP" in out or "REFUSED" in out, out  # the rogue did declare its tokens
    assert f"router {ext.endpoint}" in err and f"run id {ext.run_id}" in err, err
    last = ext.stderr.read_text().rstrip().splitlines()[-1]  # the run's own, without the agents' stderr
    assert last.startswith("diffmas run: failed: timed out after 6 s: external agent(s) 2 did not join"), err
    assert not (ext.out / "metrics.json").exists()
    print(f"EXIT {code} after {took:.1f} s: {last}")
    return err, ext, took


def test_a_refused_agent_that_declares_ready_anyway_is_named_when_the_wait_ends(tmp_path):
    err, _, took = _never_joins(tmp_path, "--refused-then-ready")
    assert "external agent(s) 2 did not join" in err, err
    assert "robot 2: refused: agent 2 speaks protocol version 99; this plant speaks protocol version" in err, err
    assert WAIT_S - 1.0 <= took < WAIT_S + 60, took  # it waits the whole timeout, and no longer than startup needs


def test_an_agent_ready_without_a_hello_is_never_admitted(tmp_path):
    err, _, took = _never_joins(tmp_path, "--ready-without-hello")
    assert "external agent(s) 2 did not join" in err and "robot 2: refused: declared ready without a Hello" in err, err
    assert WAIT_S - 1.0 <= took < WAIT_S + 60, took


def test_commands_off_their_ticks_time_are_refused_told_and_the_robot_dropped(tmp_path):
    ext = External(tmp_path, str(TWO), *SHORT, "--set", "clock.barrier_timeout=1.0", "--external", "1",
                   "--external-timeout", "60")
    try:
        rogue = ext.start(ROGUE, 1, "--wrong-t")
        began = time.monotonic()
        code, err = ext.wait(timeout=180)
        took = time.monotonic() - began
        assert rogue.wait(timeout=30) == 0, ext.output(rogue)[1]
    finally:
        ext.close()
    assert code == 0, err
    lines = err.strip().splitlines()
    print(f"EXIT {code} after {took:.1f} s: {lines}")
    refused = [x for x in lines if x.startswith("diffmas run: robot 1: a command was refused at tick 0 (t = 0.400 s)")]
    assert len(refused) == 1 and "is not tick 0's time 0.4" in refused[0], err
    assert "diffmas run: robot 1 dropped at tick 0 (t = 0.400 s): barrier timeout" in lines, err
    assert lines[-1] == "diffmas run: done with faults: robot 1 dropped at tick 0 (barrier timeout)", err
    died = read_metrics(ext.out)["faults"]["died"]
    assert [(d["agent"], d["why"]) for d in died] == [(1, "barrier timeout")], died
    assert read_metrics(ext.out)["rejected"]["plant/0"]["by_kind"].get("agent/*/cmd", 0) >= 1
