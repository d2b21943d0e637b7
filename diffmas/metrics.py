"""The metrics of a run, as ``metrics.json`` holds them (DESIGN §7)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .collector import RunResult


def pollution_metrics(t: list[float], P: list[float]) -> dict[str, float]:
    """P_max, t_max (first time of the max), P_final, P_integ = ∫ P dt (trapezoid)."""
    ta, pa = np.asarray(t), np.asarray(P)
    k = int(np.argmax(pa))
    return {
        "P_max": float(pa[k]),
        "t_max": float(ta[k]),
        "P_final": float(pa[-1]),
        "P_integ": float(np.trapezoid(pa, ta)),
    }


def build_metrics(
    result: RunResult, *, scenario: dict[str, Any], seed: int, n_agents: int, mobile: bool,
    agent_processes: int, wall: dict[str, float],
) -> dict[str, Any]:
    done = result.done
    traj: dict[str, list[list[float]]] = {str(i): [] for i in range(n_agents)}
    for t, row in zip(result.traj_t, result.positions):
        for i, (x, y) in enumerate(row):
            traj[str(i)].append([t, x, y])
    sent = done.sent if done else 0
    heard = done.heard if done else 0
    owed = done.owed if done else 0
    out: dict[str, Any] = {
        "scenario": scenario.get("name", ""),
        "seed": seed,
        "n_agents": n_agents,
        "mobile": mobile,
        **pollution_metrics(result.t, result.P),
        "sprayed": result.sprayed,
        "overdose_final": result.overdose,
        "series": {"t": list(result.t), "P": list(result.P)},
        "trajectories": traj,
        # Each beacon sent is owed to every other live agent; what did not arrive
        # in time for its tick is dropped.
        "comm": {"sent": sent, "delivered": heard, "dropped": owed - heard},
        "dropped_agents": dict(done.dropped) if done else {},
        "clock": {"late_ticks": done.late_ticks if done else 0, "late_commands": done.late_commands if done else 0},
        "rejected_messages": (done.rejected if done else 0) + result.rejected,
        "agent_processes": agent_processes,
        "wall_s": wall,
        "resolved_scenario": scenario,
    }
    return out
