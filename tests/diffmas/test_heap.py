"""diffmas.runs.heap: the plant's per-tick temporaries are reused, not faulted in again each tick."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import diffmas.execute
from diffmas.runs.request import RunRequest
from tests.helpers import ROOT


def _probe(mode: str, n: int) -> dict[str, float] | str:
    """bench/heap_probe.py in a fresh process: page faults and CPU µs per call of the
    ground truth for n robots, on a thread, with glibc's defaults or the kept heap."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"}
    env["PYTHONPATH"] = str(ROOT)
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "heap_probe.py"), mode, str(n)], capture_output=True,
                       text=True, timeout=120, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc and RUSAGE_THREAD")
@pytest.mark.parametrize("n", [16, 81])
def test_kept_memory_is_not_faulted_in_again_each_call(n):
    """N = 16: glibc's defaults trim the ~100 kB temporaries every call (~100 faults a call).
    N = 81: its adaptive mmap threshold copes alone, and the kept heap must not undo that
    (a trim threshold set alone would fix the mmap threshold at 128 kB)."""
    kept = _probe("keep", n)
    if kept == "unsupported":
        pytest.skip("this C library has no mallopt")
    assert isinstance(kept, dict)
    if n == 16:
        default = _probe("default", n)
        assert isinstance(default, dict)
        if default["faults"] < 5:
            pytest.skip(f"this C library does not give the temporaries back ({default['faults']} faults a call)")
    assert kept["faults"] < 1, kept


def test_an_inprocess_run_keeps_freed_memory_as_the_plant_does(monkeypatch, tmp_path: Path):
    calls: list[int] = []
    monkeypatch.setattr(diffmas.execute, "keep_freed_memory", lambda: calls.append(1) or True)
    from diffmas.runs.assembly import assemble
    from diffmas.scenario.root import load_scenario

    s = load_scenario(ROOT / "scenarios" / "paper" / "grouping-1x1-static.toml", ["duration=0.5"])
    req = RunRequest(scenario=s, assembly=assemble(s), out=tmp_path, run_id="heap", listen=None)
    assert diffmas.execute.execute(req, inprocess=True, quiet=True, shuffle=None, plots=False) == 0
    assert calls == [1]
