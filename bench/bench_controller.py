#!/usr/bin/env python3
"""What the controller interface costs per control tick (prints its figures; not a test).

The observations of every built-in decision of an in-process run are recorded, then
replayed two ways in this process, interleaved round by round:

- direct: ``CvtController.decide(obs)``, the built-in law alone, on the recorded observations;
- interface: what the agent node does per tick — an :class:`diffmas.agents.controller.Observation`
  built (with the neighbours' stamps), ``act(CvtController, obs, layers)`` (the call, the
  checks of the action, the layers).

It prints µs per agent-tick of each (the best round) and their ratio; the interface
must stay within 1.05× of the direct call.

    python -m bench.bench_controller [--scenario scenarios/paper/grouping-4x4-mobile.toml] [--rounds 15]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any
from unittest.mock import patch

import numpy as np

from diffmas.agents.control import CvtController
from diffmas.agents.controller import Layers, Observation, act
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def record(path: str, duration: float) -> tuple[Any, list[Observation]]:
    """(the run's assembly, the observation of every call of the built-in law in an in-process run)."""
    s = load_scenario(path, [f"duration={duration}", "recorder.enabled=false"])
    a = assemble(s)
    calls: list[Observation] = []
    law = CvtController.decide  # what the node calls, through act()

    def law_rec(self: CvtController, obs: Observation) -> Any:
        calls.append(obs)
        return law(self, obs)

    with patch.object(CvtController, "decide", law_rec):
        run_inprocess(a)
    return a, calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper" / "grouping-4x4-mobile.toml"))
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    a, calls = record(args.scenario, args.duration)
    params = a.control
    ctl = CvtController(params)
    layers = Layers(mobile=params.mobile, avoid=ctl.avoid)
    stamps_store = np.zeros(a.n_agents)

    def direct() -> None:
        for obs in calls:
            ctl.decide(obs)

    def interface() -> None:
        for k, o in enumerate(calls):
            ids = o.neighbour_ids
            obs = Observation(0.0, k, o.id, o.position, o.velocity, o.sensors, o.readings, ids, o.neighbour_positions,
                              stamps_store[ids], tuple(o.obstacles))
            act(ctl, obs, layers)

    best = {"direct": float("inf"), "interface": float("inf")}
    for _ in range(args.rounds):
        for name, fn in (("direct", direct), ("interface", interface)):
            t0 = time.process_time()
            fn()
            best[name] = min(best[name], time.process_time() - t0)
    n = len(calls)
    d, i = best["direct"] / n * 1e6, best["interface"] / n * 1e6
    print(f"{Path(args.scenario).stem}: {n} agent-ticks, best of {args.rounds} rounds: direct {d:.2f} µs, "
          f"interface {i:.2f} µs per agent-tick; ratio {i / d:.3f}x")


if __name__ == "__main__":
    main()
