#!/usr/bin/env python3
"""Whole-process run of the oracle (``harness/oracle.py``) on a paper scenario: the
reference that ``bench/bench_targets.py`` part (b) sets ``diffmas run`` against.

It reads the scenario TOML's model values (grid, integrator, dt, duration, gains, timing,
sources) with tomllib — nothing of the project is imported, so the process pays only for
Python, numpy and the simulation — and writes the oracle's P(t) summary as JSON.

    python -m bench.oracle_run scenarios/paper/grouping-4x4-mobile.toml [--out oracle.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import tomllib

from harness import oracle


def oracle_config(scenario: dict) -> dict:
    """The oracle's cfg dict for a scenario's table (defaults where the file is silent)."""
    plant, agents = scenario.get("plant", {}), scenario.get("agents", {})
    sensors = scenario.get("sensors", {})
    cfg: dict = {"duration": scenario.get("duration", 5.0)}
    for key in ("diffusivity", "boundary", "intervals", "dt", "integrator", "sources"):
        if key in plant:
            cfg[key] = plant[key]
    if "clip_negative" in sensors:
        cfg["clip_negative"] = sensors["clip_negative"]
    for key in ("grid", "mobile", "kp", "kv", "spray_gain", "start_time", "control_period"):
        if key in agents:
            cfg[key] = agents[key]
    return cfg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    res = oracle.simulate(oracle_config(tomllib.loads(a.scenario.read_text())))
    summary = {k: res[k] for k in ("P_max", "t_max", "P_final", "P_integ", "steps", "robot_count")}
    text = json.dumps(summary, indent=1)
    if a.out is None:
        print(text)
    else:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
