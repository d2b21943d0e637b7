"""`diffmas sweep --resume` after a Ctrl-C halfway through a local sweep over real processes.

The interrupted sweep stops its runs within 5 s and leaves only complete run directories;
the resumed sweep runs exactly the runs that were missing (counted) and its table equals
an uninterrupted sweep's.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from harness.daskprocs import descendants
from harness.sweepfiles import NAMES, assert_rows_equal, reduced, rows
from tests.helpers import ROOT, run_cli

pytestmark = pytest.mark.integration

def _rows(out):
    t = json.loads((out / "table.json").read_text())
    return t, rows(t)


def test_resume_after_sigint_runs_only_the_missing_runs(tmp_path):
    path = reduced(tmp_path, extra="jobs = 1")
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "diffmas", "sweep", path, "--out", str(out), "--no-plots"],
                            env=env, text=True, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, cwd=ROOT)
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and proc.poll() is None:  # halfway: two done, the third running
            if len(list((out / "runs").glob("*/run.json"))) >= 2 and len(descendants(proc.pid)) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read()
        kids = descendants(proc.pid)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        exited = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert exited < 5.0, exited
    assert not [k for k in kids if os.path.exists(f"/proc/{k}") and
                open(f"/proc/{k}/stat").read().split()[2] != "Z"], "a run's process outlived the sweep"
    finished = {p.parent.name for p in (out / "runs").glob("*/run.json")}
    assert 2 <= len(finished) < 4
    assert {p.name for p in (out / "runs").iterdir()} == finished  # no half-written run directory

    resumed = run_cli("sweep", path, "--out", str(out), "--no-plots", "--resume", timeout=240)
    assert resumed.returncode == 0, resumed.stderr
    table, got = _rows(out)
    missing = set(NAMES) - finished
    assert table["wall"]["skipped"] == len(finished)
    assert set(table["wall"]["per_run_s"]) == missing  # only the missing runs ran
    assert f"{len(finished)} already finished (--resume), {len(missing)} to run" in resumed.stderr
    assert f"{len(missing)} of {len(missing)} runs finished ({len(finished)} already finished" in resumed.stderr

    clean = run_cli("sweep", path, "--out", str(tmp_path / "clean"), "--no-plots", "--quiet", timeout=240)
    assert clean.returncode == 0, clean.stderr
    _, want = _rows(tmp_path / "clean")
    assert_rows_equal(got, want)
