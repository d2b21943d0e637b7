"""clock.mode = "realtime": the plant follows the wall clock × rate, with no barrier."""

from __future__ import annotations

import pytest

from conftest import PAPER, read_metrics, run_cli

pytestmark = pytest.mark.integration


def test_realtime_run_follows_the_wall_clock(tmp_path):
    out = tmp_path / "rt"
    proc = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--out", str(out), "--quiet", "--no-plots",
                   "--set", "clock.mode=realtime", "--set", "clock.rate=4.0", "--set", "duration=2.0", timeout=120)
    assert proc.returncode == 0, proc.stderr
    m = read_metrics(out)
    # 2 simulated seconds at 4x take 0.5 s of wall time, however late the agents are.
    assert 0.45 <= m["wall_s"]["sim"] <= 4.0  # never ahead of the clock; behind only when the machine is overloaded
    assert len(m["series"]["t"]) == 1001
    assert set(m["clock"]) == {"late_ticks", "late_commands"}
    assert m["comm"]["sent"] == 4 * 8  # 8 ticks from 0.4 s to 1.8 s, 4 radios each


def test_realtime_with_inprocess_is_bad_input(tmp_path):
    proc = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--inprocess", "--set", "clock.mode=realtime",
                   "--out", str(tmp_path / "x"), timeout=60)
    assert proc.returncode == 2 and "realtime" in proc.stderr
