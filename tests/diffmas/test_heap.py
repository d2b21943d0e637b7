"""diffmas.heap: the plant's per-tick temporaries are reused, not faulted in again each tick."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

import diffmas.execute
from diffmas.run_cmd import RunRequest

# In a fresh process (glibc's thresholds untouched), on a thread as in the plant: minor page
# faults per call of the diagnostics' ground truth at N = 16, with glibc's defaults or after
# keep_freed_memory().
FAULTS = r"""
import resource, sys, threading
import numpy as np
from plant.grid import Grid
from plant.truth import true_owner
from diffmas.heap import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
sensors, rng, out = Grid(30).nodes, np.random.default_rng(1), []
def work():
    for _ in range(20):
        true_owner(sensors, rng.random((16, 2)), list(range(16)))
    f0 = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    for _ in range(100):
        true_owner(sensors, rng.random((16, 2)), list(range(16)))
    out.append((resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - f0) / 100)
t = threading.Thread(target=work)
t.start()
t.join()
print(out[0])
"""


def _faults(mode: str) -> float:
    r = subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    return float(r.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc and RUSAGE_THREAD")
def test_kept_memory_is_not_faulted_in_again_each_call():
    default, kept = _faults("default"), _faults("keep")
    if default < 5:
        pytest.skip(f"this C library does not give the temporaries back ({default} faults per call)")
    assert kept < 1, (default, kept)


def test_an_inprocess_run_keeps_freed_memory_as_the_plant_does(monkeypatch, tmp_path: Path):
    calls: list[int] = []
    monkeypatch.setattr(diffmas.execute, "keep_freed_memory", lambda: calls.append(1) or True)
    from diffmas.assembly import assemble
    from diffmas.scenario import load_scenario

    s = load_scenario(ROOT / "scenarios" / "paper" / "grouping-1x1-static.toml", ["duration=0.5"])
    req = RunRequest(scenario=s, assembly=assemble(s), out=tmp_path, run_id="heap", listen=None)
    assert diffmas.execute.execute(req, inprocess=True, quiet=True, shuffle=None, plots=False) == 0
    assert calls == [1]
