"""Ctrl-C (or SIGTERM) to `diffmas run` in every phase: prompt exit, no orphans, a finalised MCAP file.

The phases are told apart by the launcher's own phase lines on stderr ("forked N
processes" — before any node is ready; "... ready ...; running"; "the plant's run ended ...;
shutting down"; "writing plots"), so each signal lands where it is meant to.
"""

from __future__ import annotations

import signal
import time

import pytest
from mcap.reader import make_reader

from tests.helpers import PAPER
from tests.integration.runwatch import RunWatch, wait_gone

pytestmark = pytest.mark.integration


def _finalised(path) -> int:
    """Message count of a finalised MCAP file (fails if it has no summary)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None, f"{path} is not finalised"
    return summary.statistics.message_count


INTERRUPTED = 130
"""The exit status of an interrupted ``diffmas run`` (128 + SIGINT, as a shell reports it)."""


def _still_plotting(run: RunWatch, out) -> bool:
    """The run is still waiting for its plots (it has not written its results)."""
    return run.proc.poll() is None and not (out / "metrics.json").exists()


def _interrupted(run: RunWatch, sig: int, out) -> None:
    """Signal the run; it must exit 130 within 5 s saying so, leaving no child and no
    ``metrics.json``."""
    t0 = run.signal(sig)
    code = run.wait(timeout=10)
    took = time.monotonic() - t0
    err = run.finish()
    assert took < 5.0, err
    print(f"{signal.Signals(sig).name}: exited {code} after {took:.2f} s")
    assert code == INTERRUPTED, err
    assert "diffmas: interrupted" in err, err
    assert not wait_gone(list(run.seen), 5.0), f"orphaned children: {run.seen}"
    assert "Traceback" not in err, err
    assert not (out / "metrics.json").exists()  # an interrupted run writes no results


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_exits_cleanly(tmp_path, sig):
    out = tmp_path / "out"
    # A long run, so that the signal surely lands while it is running.
    run = RunWatch("run", str(PAPER / "grouping-4x4-mobile.toml"), "--out", str(out), "--quiet",
                   "--set", "duration=60.0")
    try:
        mcap = out / "run.mcap"
        deadline = time.monotonic() + 60
        # Running = the recorder has written past the file header (bounded wait, no fixed sleep).
        while not (mcap.exists() and mcap.stat().st_size > 50_000):
            assert run.proc.poll() is None, run.stderr()
            assert time.monotonic() < deadline, "the run never got going"
            time.sleep(0.02)
        assert len(run.kids()) >= 18  # router, plant, 16 agents, recorder
        _interrupted(run, sig, out)
        assert _finalised(mcap) > 0
    finally:
        run.close()


@pytest.mark.parametrize("phase,line", [
    ("startup", "forked"),                   # every child forked, none ready yet
    ("running", "; running"),
    ("shutdown", "shutting down"),           # the recorder finalising, children exiting
    ("plots", "writing plots"),              # every child gone, the launcher plotting
])
def test_sigint_in_every_phase(tmp_path, phase, line):
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        run = RunWatch("run", str(PAPER / "grouping-2x2-mobile.toml"), "--out", str(out), "--set", "duration=3.0")
        run.wait_line(line)
        if phase != "plots" or _still_plotting(run, out):
            break
        # The plots are drawn while the nodes end, so they may be done by the time the
        # phase's line is read: the run ended on its own, before any signal; run again.
        assert run.wait(timeout=10) == 0, run.finish()
        run.close()
    else:
        pytest.skip("the plots were done before a signal could land in their phase, 3 times")
    try:
        _interrupted(run, signal.SIGINT, out)
        if phase == "startup" and not (out / "run.mcap").exists():
            return  # the recorder had not created its file yet: nothing to finalise
        _finalised(out / "run.mcap")
    finally:
        run.close()


def test_a_killed_launcher_leaves_no_hidden_plot_directory(tmp_path):
    # SIGKILL cannot be handled: the children learn of it from the kernel (their
    # parent-death signal) and end; the plot worker takes its drawing directory with it.
    out = tmp_path / "out"
    run = RunWatch("run", str(PAPER / "grouping-2x2-mobile.toml"), "--out", str(out), "--set", "duration=3.0")
    try:
        run.wait_line("; running")
        assert list(out.glob(".plots-*")), "the plot worker draws into a hidden directory"
        run.signal(signal.SIGKILL)
        assert run.wait(timeout=10) == -signal.SIGKILL
        assert not wait_gone(list(run.seen), 10.0), f"orphaned children: {run.seen}"
        assert not list(out.glob(".plots-*")), sorted(p.name for p in out.iterdir())
    finally:
        run.close()
