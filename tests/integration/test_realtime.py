"""clock.mode = "realtime": the plant follows the wall clock × rate, with no barrier."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import PAPER, read_metrics, run_cli

pytestmark = pytest.mark.integration


def test_realtime_run_follows_the_wall_clock(tmp_path):
    out = tmp_path / "rt"
    proc = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--out", str(out), "--quiet", "--no-plots",
                   "--set", "clock.mode=realtime", "--set", "clock.rate=4.0", "--set", "duration=2.0", timeout=120)
    assert proc.returncode == 0, proc.stderr
    m = read_metrics(out)
    # 2 simulated seconds at 4x take at least 0.5 s of wall time, however late the agents
    # are: the launcher's sim time starts before its Start message, the plant's clock at
    # its first poll after it, and ends once the plant's Done is in (one monotonic clock).
    assert m["wall_s"]["sim"] >= 2.0 / 4.0  # never ahead of the clock
    assert len(m["series"]["t"]) == 1001
    assert set(m["clock"]) == {"late_ticks", "late_commands"}
    assert m["comm"]["transmitted"] == m["comm"]["sent"] == 4 * 8  # 8 ticks from 0.4 s to 1.8 s, 4 radios each


def test_realtime_with_inprocess_is_bad_input(tmp_path):
    proc = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--inprocess", "--set", "clock.mode=realtime",
                   "--out", str(tmp_path / "x"), timeout=60)
    assert proc.returncode == 2 and "realtime" in proc.stderr


HOG = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` so far (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_realtime_under_cpu_contention_completes_and_reports_late_ticks(tmp_path):
    """Two CPU hogs (one per core, started and ended here by pid) while realtime runs go on.

    At 4x the run must still complete with every plant step in its series, never ahead of
    the wall clock.  At 1000x — a control period of 0.2 ms of wall time, less than this
    machine needs to step it — the plant cannot keep up: it catches up through the
    backlog (no step skipped) and counts the ticks it published late.
    """
    hogs = [subprocess.Popen([sys.executable, "-c", HOG.format(s=300)]) for _ in range(os.cpu_count() or 2)]
    try:
        cpu0 = [_cpu_s(h.pid) for h in hogs]
        for rate, out in ((4.0, tmp_path / "rt4"), (1000.0, tmp_path / "rt1000")):
            proc = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--out", str(out), "--quiet", "--no-plots",
                           "--set", "clock.mode=realtime", "--set", f"clock.rate={rate}", "--set", "duration=2.0",
                           timeout=180)
            assert proc.returncode == 0, proc.stderr
            m = read_metrics(out)
            assert len(m["series"]["t"]) == 1001 and m["series"]["t"][-1] == pytest.approx(2.0)
            assert m["wall_s"]["sim"] >= 2.0 / rate  # never ahead of the clock (as above)
            # each of the 8 ticks is late at most once, each of its 4 commands too
            assert m["clock"]["late_ticks"] <= 8 and m["clock"]["late_commands"] <= 4 * 8
            print(f"realtime {rate:g}x under {len(hogs)} CPU hogs: {m['clock']}, sim {m['wall_s']['sim']:.2f} s wall")
            if rate == 1000.0:
                assert m["clock"]["late_ticks"] > 0, m["clock"]
        assert all(h.poll() is None for h in hogs), "a hog ended early: the runs were not under contention"
        used = [_cpu_s(h.pid) - c for h, c in zip(hogs, cpu0)]
        print(f"CPU the hogs took during the runs: {used} s")
        assert all(u >= 0.1 for u in used), f"a hog got (almost) no CPU: the runs were not under contention: {used}"
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
