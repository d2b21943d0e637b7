"""Runs that several tests assert on, computed once per test session.

An in-process run of a scenario and the oracle's run of a configuration are pure
functions of their input (the runs are deterministic; tests/test_closed_loop.py and
tests/integration/test_run_processes.py show it), so a test that only reads a run's
result can share it with every other test of the same input instead of computing it
again.  A test that checks determinism itself, or that changes a run (taps, a hub of its
own, a swapped core), runs its own.

The results are shared objects: callers read them and never change them.
"""

from __future__ import annotations

import json
from typing import Any

from diffmas.runs.assembly import assemble
from diffmas.runs.collector import RunResult
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import Scenario, scenario_to_dict
from harness import oracle

_runs: dict[str, RunResult] = {}
_oracle: dict[str, dict[str, Any]] = {}


def _key(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


def inprocess(s: Scenario) -> RunResult:
    """``run_inprocess(assemble(s))``, once per session for each resolved scenario
    (equal resolved scenarios, however they were loaded, share one run)."""
    key = _key(scenario_to_dict(s))
    if key not in _runs:
        _runs[key] = run_inprocess(assemble(s))
    return _runs[key]


def oracle_run(cfg: dict[str, Any]) -> dict[str, Any]:
    """``oracle.simulate(cfg)``, once per session for each configuration."""
    key = _key(cfg)
    if key not in _oracle:
        _oracle[key] = oracle.simulate(cfg)
    return _oracle[key]
