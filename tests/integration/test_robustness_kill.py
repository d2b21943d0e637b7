"""SIGKILL of one process of a live run (issue 7, item 3): a defined outcome for each.

- an agent: the run carries on without it and ``faults.died`` says who died when;
- the plant, the router: the run fails with exit 1 and a message naming the process,
  its pid, the signal and the tick, within 10 s;
- the recorder: the same, and ``diffmas recover`` saves what its file holds.

Never a hang, never an orphan: every child the launcher started (found in ``/proc``) is
gone when it exits.  (The in-memory counterpart of an agent's death is ``[faults] kill``
with ``--inprocess``, tests/diffmas/test_comm_inprocess.py.)
"""

from __future__ import annotations

import os
import re
import signal
import time

import pytest
from mcap.reader import make_reader

from tests.helpers import KILL_LOSS_S, PAPER, read_metrics, run_cli
from tests.integration.runwatch import RunWatch, wait_gone

pytestmark = pytest.mark.integration

SCENARIO = str(PAPER / "grouping-2x2-mobile.toml")


def _start(tmp_path, duration: float) -> RunWatch:
    run = RunWatch("run", SCENARIO, "--out", str(tmp_path / "out"), "--no-plots", "--set", f"duration={duration}")
    run.wait_line("; running")
    mcap = tmp_path / "out" / "run.mcap"
    end = time.monotonic() + 60
    while not (mcap.exists() and mcap.stat().st_size > 60_000):  # some ticks in: mid-run
        assert run.proc.poll() is None, run.stderr()
        assert time.monotonic() < end, "the run never got going"
        time.sleep(0.01)
    return run


def test_sigkill_of_an_agent_the_run_carries_on(tmp_path):
    run = _start(tmp_path, 10.0)
    try:
        victim = run.kid("agent-2")
        os.kill(victim, signal.SIGKILL)
        assert run.wait(timeout=120) == 0, run.stderr()
        err = run.finish()
        assert re.search(rf"agent-2 process \(pid {victim}\) died with signal 9 \(SIGKILL\) at tick \d+", err), err
        assert not wait_gone(list(run.seen)), f"orphans: {run.seen}"
        m = read_metrics(tmp_path / "out")
        died = m["faults"]["died"]
        assert [d["agent"] for d in died] == [2] and died[0]["why"] == "lost liveliness"
        assert 0 < died[0]["tick"] < 48 and died[0]["planned_at"] is None
        # dropped at the tick it was waited on: that tick's time (ticks every 0.2 s from 0.4 s)
        assert died[0]["t"] == pytest.approx(0.4 + 0.2 * died[0]["tick"], abs=1e-9)
        assert m["series"]["t"][-1] == pytest.approx(10.0)
        assert "agent/2" not in m["rejected"] and "agent/3" in m["rejected"]  # the dead report nothing
        # Said as it happened, and in the run's last line.
        tick = died[0]["tick"]
        assert f"diffmas run: robot 2 dropped at tick {tick} (t = {died[0]['t']:.3f} s): lost liveliness" in err, err
        assert err.rstrip().splitlines()[-1] == f"diffmas run: done with faults: robot 2 dropped at tick {tick} " \
            "(lost liveliness)", err
    finally:
        run.close()


@pytest.mark.parametrize("victim", ["plant", "router", "recorder"])
def test_sigkill_of_a_critical_process_fails_the_run_promptly(tmp_path, victim):
    run = _start(tmp_path, 60.0)
    try:
        pid = run.kid(victim)
        killed_wall = time.time()  # the recorder stamps log_time from this clock
        os.kill(pid, signal.SIGKILL)
        t0 = time.monotonic()
        code = run.wait(timeout=30)
        took = time.monotonic() - t0
        err = run.finish()
        assert code == 1, err
        assert took < 10.0, f"{took:.1f} s to fail:\n{err}"
        print(f"SIGKILL of the {victim}: diffmas run exited 1 after {took:.2f} s")
        assert re.search(rf"diffmas run: failed: {victim} process \(pid {pid}\) died with signal 9 \(SIGKILL\) "
                         rf"at tick \d+ \(t = [0-9.]+ s\)", err), err
        assert "Traceback" not in err, err
        assert not wait_gone(list(run.seen)), f"orphans: {run.seen}"
        mcap = tmp_path / "out" / "run.mcap"
        if victim != "recorder":  # the recorder was told to stop: its file is finalised
            with open(mcap, "rb") as f:
                assert make_reader(f).get_summary().statistics.message_count > 0
            return
        assert f"diffmas recover {mcap}" in err
        fixed = tmp_path / "fixed.mcap"
        rec = run_cli("recover", str(mcap), "-o", str(fixed), timeout=60)
        assert rec.returncode == 3, rec.stdout + rec.stderr  # a killed recorder's file is cut short
        with open(fixed, "rb") as f:
            reader = make_reader(f)
            assert reader.get_summary().statistics.message_count > 0
            last = max(m.log_time for _, _, m in reader.iter_messages(log_time_order=False)) / 1e9
        # Traffic flowed until the kill (mid-run, lockstep): what is lost is its last fraction of a second.
        assert last >= killed_wall - KILL_LOSS_S, f"the recovered file ends {killed_wall - last:.2f} s before the kill"
    finally:
        run.close()
