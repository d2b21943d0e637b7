"""The scale scenario (issue 7: 20 × 20 = 400 agent processes, range-limited) over real processes.

400 processes take tens of seconds on a 2-core machine — too slow for the suite's budget — so
this runs the same scenario file, the same launcher path and the same Zenoh configuration with
a smaller grid; ``python -m bench.bench_scale`` runs the 400 (and the curve N = 4 … 400).
"""

from __future__ import annotations

import json

import pytest

from tests.helpers import ROOT, read_metrics, run_cli

pytestmark = pytest.mark.integration

SCALE = ROOT / "scenarios" / "scale" / "grid-20x20.toml"
VARIES = ("wall_s", "agent_processes")


def _run(tmp_path, name, *extra, timeout=240.0):
    out = tmp_path / name
    proc = run_cli("run", str(SCALE), "--out", str(out), "--quiet", "--no-plots", *extra, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return read_metrics(out)


def test_scale_scenario_with_49_agent_processes_equals_inprocess(tmp_path):
    # The search scaled to a 7 × 7 grid's spacing (1/8); a range of 4 spacings certifies every cell.
    grid = [f"--set={k}={v}" for k, v in {"agents.grid": 7, "agents.spray_gain": 6.53, "comm.range": 0.5,
                                           "comm.search_start": 0.13125, "comm.search_step": 0.065625}.items()]
    a = _run(tmp_path, "p", *grid, "--shuffle-start", "3")
    b = _run(tmp_path, "i", *grid, "--inprocess")
    assert a["n_agents"] == 49 and a["agent_processes"] == 49 and b["agent_processes"] == 1
    assert a["comm"]["certification_rate"] == 1.0  # range-limited, every cell certified
    assert 0 < a["comm"]["delivered"] < 49 * 48 * 23  # range-limited: fewer than broadcast
    strip = lambda m: json.dumps({k: v for k, v in m.items() if k not in VARIES}, sort_keys=True)  # noqa: E731
    assert strip(a) == strip(b)
