"""The obstacle-free twin of a scenario: what avoiding the obstacles cost (MODEL §5 metrics).

The twin is the same scenario (same seed, so the same start jitter and sensor noise)
with its ``[[obstacles]]`` removed; without obstacles avoidance is inactive, so the
twin runs the paper's law.  It runs in-process over the in-memory bus, which equals the
multi-process run of the same scenario (DESIGN §4), so ``diffmas run`` and
``diffmas analyze`` both get the same figures.
"""

from __future__ import annotations

from typing import Any

import msgspec

from .assembly import assemble
from .inprocess import run_inprocess
from .metrics import avoidance_cost, pollution_metrics
from .scenario import Scenario


def add_avoidance_cost(metrics: dict[str, Any], s: Scenario) -> None:
    """Put ``obstacles.cost`` into ``metrics`` when the scenario has obstacles and
    ``avoidance.twin`` is on (the twin's P_max, t_max, P_final, P_integ and the run's in %)."""
    if not s.obstacles or not s.avoidance.twin or "obstacles" not in metrics:
        return
    twin = run_inprocess(assemble(msgspec.structs.replace(s, obstacles=())), run_id="twin")
    metrics["obstacles"]["cost"] = avoidance_cost(metrics, pollution_metrics(twin.t, twin.P))
