"""Ctrl-C to `diffmas run` mid-run: prompt exit, no orphans, a finalised MCAP file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from conftest import PAPER, ROOT

pytestmark = pytest.mark.integration


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out.update(int(t) for t in text)
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_exits_cleanly(tmp_path, sig):
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # A long run, so that the signal surely lands while it is running.
    proc = subprocess.Popen([sys.executable, "-m", "diffmas", "run", str(PAPER / "grouping-4x4-mobile.toml"),
                             "--out", str(out), "--quiet", "--set", "duration=60.0"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        mcap = out / "run.mcap"
        deadline = time.monotonic() + 60
        # Running = the recorder has written past the file header (bounded wait, no fixed sleep).
        while not (mcap.exists() and mcap.stat().st_size > 50_000):
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "the run never got going"
            time.sleep(0.02)
        kids = _children(proc.pid)
        assert len(kids) >= 18  # router, plant, 16 agents, recorder
        t0 = time.monotonic()
        proc.send_signal(sig)
        proc.wait(timeout=10)
        assert time.monotonic() - t0 < 5.0
        assert proc.returncode != 0
        end = time.monotonic() + 5
        while any(_alive(k) for k in kids) and time.monotonic() < end:
            time.sleep(0.02)
        assert not [k for k in kids if _alive(k)], "orphaned children"
        with open(mcap, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics.message_count > 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
