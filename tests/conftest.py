"""Shared test helpers: running the CLI, the oracle's configuration of a scenario."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper"
sys.path.insert(0, str(Path(__file__).resolve().parent))


def run_cli(*args: str, timeout: float = 180.0, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m diffmas ARGS`` bounded in time; the child cleans up its own processes."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "diffmas", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT, env=env)


def read_metrics(out: Path) -> dict[str, Any]:
    return json.loads((out / "metrics.json").read_text())


def oracle_config(scenario: Any) -> dict[str, Any]:
    """The oracle's cfg dict for a loaded :class:`diffmas.scenario.Scenario`."""
    s = scenario
    cfg: dict[str, Any] = {
        "duration": s.duration, "diffusivity": s.plant.diffusivity, "boundary": s.plant.boundary,
        "intervals": s.plant.intervals, "dt": s.plant.dt, "integrator": s.plant.integrator,
        "sources": [{"position": list(src.position), "rate": src.rate, "decay": src.decay} for src in s.plant.sources],
        "clip_negative": s.sensors.clip_negative, "mobile": s.agents.mobile, "kp": s.agents.kp, "kv": s.agents.kv,
        "spray_gain": s.agents.spray_gain, "start_time": s.agents.start_time,
        "control_period": s.agents.control_period,
    }
    if s.agents.grid is not None:
        cfg["grid"] = s.agents.grid
    else:
        cfg["positions"] = [list(p) for p in s.agents.positions]
    return cfg


@pytest.fixture
def paper() -> Path:
    return PAPER


VOLATILE = ("wall_s", "rejected", "rejected_messages")
"""metrics.json keys that differ between runs of one scenario (wall times) or that count
what was injected into a run (refused payloads)."""


def comparable(metrics: dict[str, Any]) -> dict[str, Any]:
    """``metrics`` without the :data:`VOLATILE` keys: what two runs of a scenario share."""
    return {k: v for k, v in metrics.items() if k not in VOLATILE}
