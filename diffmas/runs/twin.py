"""The obstacle-free twin of a scenario: what avoiding the obstacles cost (docs/model.md, Obstacles).

The twin is the same scenario (same seed, so the same start jitter and sensor noise)
with its ``[[obstacles]]`` removed; without obstacles avoidance is inactive, so the
twin runs the paper's law.  It runs in-process over the in-memory bus, which equals the
multi-process run of the same scenario (docs/architecture.md, Determinism), so ``diffmas run`` and
``diffmas analyze`` both get the same figures.
"""

from __future__ import annotations

import msgspec

from diffmas.runs.assembly import assemble
from diffmas.runs.collector import RunResult
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import Scenario


def twin_result(s: Scenario) -> RunResult:
    """The run of ``s`` with its ``[[obstacles]]`` removed, in-process (run id ``twin``)."""
    return run_inprocess(assemble(msgspec.structs.replace(s, obstacles=())), run_id="twin")
