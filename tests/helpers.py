"""The tests' shared helpers: running the CLI, the oracle's configuration of a scenario."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from harness.paths import PAPER as PAPER  # the tests take it from here
from harness.paths import ROOT


def run_cli(*args: str, timeout: float = 180.0, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m diffmas ARGS`` bounded in time; the child cleans up its own processes."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "diffmas", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT, env=env)


def read_metrics(out: Path) -> dict[str, Any]:
    return json.loads((out / "metrics.json").read_text())


def oracle_config(scenario: Any, spray_gain: float | None = None) -> dict[str, Any]:
    """The oracle's cfg dict for a loaded :class:`diffmas.scenario.root.Scenario`.

    The spray gain is the oracle's own (its Table II value for the grid), not the one
    the project resolved, unless ``spray_gain`` is given: a wrong gain in a scenario
    file or in the project's defaults then shows as a difference.
    """
    s = scenario
    cfg: dict[str, Any] = {
        "duration": s.duration, "diffusivity": s.plant.diffusivity, "boundary": s.plant.boundary,
        "intervals": s.plant.intervals, "dt": s.plant.dt, "integrator": s.plant.integrator,
        "sources": [{"position": list(src.position), "rate": src.rate, "decay": src.decay} for src in s.plant.sources],
        "clip_negative": s.sensors.clip_negative, "mobile": s.agents.mobile, "kp": s.agents.kp, "kv": s.agents.kv,
        "start_time": s.agents.start_time,
        "control_period": s.agents.control_period,
    }
    if spray_gain is not None:
        cfg["spray_gain"] = spray_gain
    if s.agents.grid is not None:
        cfg["grid"] = s.agents.grid  # the oracle's own layout (and gain) for the grid ...
    if s.agents.grid is None or s.agents.start_jitter > 0.0:
        cfg["positions"] = [list(p) for p in s.initial_positions]  # ... unless the seed moved the starts
    return cfg


SLACK_S = 0.25
"""The machine's slack (wall seconds), stated once for every test that bounds wall time:
how late a process of the tests may be scheduled, or a message or a pipe line read, on a
shared 2-core machine under load.  A wall-time bound is what the scenario implies, widened
by this much and no more; where a bound holds by construction (e.g. a realtime run never
ends before duration / rate) it is asserted without it."""

KILL_LOSS_S = 0.5
"""A recorder killed with SIGKILL loses at most the traffic of this last fraction of a
second (it closes a chunk every 0.1 s; a closed chunk is compressed and written by its
second thread, which a kill may also catch with one chunk in hand)."""

ORACLE_REL = 1e-9
"""How closely the project's pollution values must equal the oracle's (relative).

The two implement one model with the same arithmetic but for the order of the sums in
the Laplacian (the project's matrix products against the oracle's five slices), so
they differ by rounding alone: ~5e-16 relative per sample, growing at most with the
number of steps (2,500 × 1.1e-16 ≈ 3e-13 for 5 s).  1e-9 leaves three orders of margin
above that."""
ORACLE_POS = 1e-9
"""How closely trajectories must equal the oracle's (domain lengths; rounding only, as above)."""
TRAJ_EVERY = 5
"""metrics.json ``trajectories`` hold every 5th plant step (0.01 s at dt = 0.002), from t = 0."""


def assert_equals_oracle(m: dict[str, Any], ref: dict[str, Any], dt: float) -> None:
    """Every pollution metric, the whole P(t) series and every trajectory sample of the
    metrics.json-shaped ``m`` equal the oracle's ``ref`` (``oracle.simulate``)."""
    for k in ("P_max", "P_final", "P_integ"):
        assert m[k] == pytest.approx(ref[k], rel=ORACLE_REL, abs=1e-12), (k, m[k], ref[k])
    # t_max is a time of the series: the same sample, so the same float (half a step would do).
    assert m["t_max"] == pytest.approx(ref["t_max"], abs=dt / 1000), ("t_max", m["t_max"], ref["t_max"])
    t, P = m["series"]["t"], m["series"]["P"]
    assert len(t) == len(ref["t"]) and len(P) == len(ref["P"])
    np.testing.assert_allclose(t, ref["t"], rtol=0, atol=dt / 1000)
    np.testing.assert_allclose(P, ref["P"], rtol=ORACLE_REL, atol=1e-12)
    traj = m["trajectories"]
    assert sorted(traj, key=int) == sorted(ref["trajectories"], key=int)
    for r, samples in traj.items():
        want = np.asarray(ref["trajectories"][r])[::TRAJ_EVERY]
        got = np.asarray(samples)
        assert got.shape == want.shape, (r, got.shape, want.shape)
        np.testing.assert_allclose(got[:, 0], want[:, 0], rtol=0, atol=dt / 1000, err_msg=f"robot {r}: times")
        np.testing.assert_allclose(got[:, 1:], want[:, 1:], rtol=0, atol=ORACLE_POS, err_msg=f"robot {r}: positions")


def result_metrics(result: Any) -> dict[str, Any]:
    """The pollution metrics, ``series`` and ``trajectories`` of an in-process
    :class:`diffmas.runs.collector.RunResult`, shaped as in metrics.json."""
    from diffmas.report.metrics import pollution_metrics

    traj: dict[str, list[list[float]]] = {}
    for t, row in zip(result.traj_t, result.positions):
        for i, (x, y) in enumerate(row):
            traj.setdefault(str(i), []).append([t, x, y])
    return {**pollution_metrics(result.t, result.P), "series": {"t": result.t, "P": result.P}, "trajectories": traj}




VOLATILE = ("wall_s", "rejected", "rejected_messages")
"""metrics.json keys that differ between runs of one scenario (wall times) or that count
what was injected into a run (refused payloads)."""


def comparable(metrics: dict[str, Any], *also: str) -> dict[str, Any]:
    """``metrics`` without the :data:`VOLATILE` keys (and the keys ``also``): what two
    runs of a scenario share."""
    return {k: v for k, v in metrics.items() if k not in VOLATILE and k not in also}


def wait_until(cond: Callable[[], bool], timeout: float) -> bool:
    """Poll ``cond`` every 5 ms until it holds or ``timeout`` wall seconds pass; its last value."""
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)
    return cond()
