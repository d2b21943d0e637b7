#!/usr/bin/env python3
"""What obstacle avoidance costs in CPU (prints its figures; not a test).

In one process, on this machine, for each scenario of scenarios/obstacles/:
  (a) CPU per agent decision (the built-in CvtController through agents.controller.act, as
      the node runs it) with the robot's perceived obstacles and avoidance on, against the
      same decisions with avoidance off
      (ratio measured in the same run, on the states recorded from an in-process run);
  (b) CPU per plant step with the ground-truth safety monitor, against the same plant
      without obstacles.

    python -m bench.bench_obstacles [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from bench.report import Table, emit
from diffmas.agents.avoidance import Sensed
from diffmas.agents.control import CvtController
from diffmas.agents.controller import Layers, Observation, act
from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick
from diffmas.plant.world import PlantCore
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def _cpu(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def bench(path: Path, repeat: int, table: Table) -> None:
    s = load_scenario(path)
    a = assemble(s)
    keys = Keys("bench")
    states: list[AgentTick] = []

    def tap_state(key: str, payload: bytes) -> None:
        states.append(codec.decode(AgentTick, payload))

    run_inprocess(a, run_id="bench", taps=((keys.all_agent_ticks, tap_state),))
    cases = []
    for st in states:
        obs = [Sensed(o.kind, np.asarray(o.center), o.radius, np.asarray(o.vertices, dtype=float).reshape(-1, 2),
                      np.asarray(o.velocity), o.risk, o.moving) for o in st.obstacles]
        others = [b for b in states if b.tick == st.tick and b.agent != st.agent]
        ids = np.array([b.agent for b in others], dtype=np.int64)
        pos = np.array([b.position for b in others], dtype=float).reshape(-1, 2)
        cases.append(Observation(st.t, st.tick, st.agent, np.asarray(st.position), np.asarray(st.velocity),
                                 a.sensors_xy, st.readings(), ids, pos, np.zeros(len(ids)), tuple(obs)))
    off = dataclasses.replace(a.control, avoid=None)

    def run(params):
        ctl = CvtController(dataclasses.replace(params, comm=dataclasses.replace(params.comm, seek=None)))
        layers = Layers(mobile=params.mobile, avoid=ctl.avoid)

        def go():
            for obs in cases:
                act(ctl, obs, layers)
        return go

    t_on = _cpu(run(a.control), repeat) / len(cases)
    t_off = _cpu(run(off), repeat) / len(cases)
    steps = 1500
    free = dataclasses.replace(a.plant, obstacles=(), forbidden=())
    p_on = _cpu(lambda: PlantCore(a.plant, a.positions).advance(steps), repeat) / steps
    p_off = _cpu(lambda: PlantCore(free, a.positions).advance(steps), repeat) / steps
    print(f"{path.stem:16s} decide {t_on * 1e3:6.3f} ms vs {t_off * 1e3:6.3f} ms without avoidance (x{t_on / t_off:4.2f}, "
          f"{len(cases)} decisions); plant step {p_on * 1e3:6.3f} ms vs {p_off * 1e3:6.3f} ms (x{p_on / p_off:4.2f})")
    table.add(path.stem, len(cases), f"{t_on * 1e3:.3f}", f"{t_off * 1e3:.3f}", f"{t_on / t_off:.2f}",
              f"{p_on * 1e3:.3f}", f"{p_off * 1e3:.3f}", f"{p_on / p_off:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    table = Table(f"CPU of obstacle avoidance (ms, best of {args.repeat}; on and off measured side by side)",
                  ["scenario", "decisions", "decide with avoidance", "decide without", "ratio",
                   "plant step with safety monitor", "plant step without obstacles", "ratio "],
                  note="decide: the built-in CvtController through act() on the states recorded from an in-process run; plant "
                       "step: PlantCore.advance with the ground-truth safety monitor against the same plant "
                       "without obstacles.")
    for path in sorted((ROOT / "scenarios" / "obstacles").glob("*.toml")):
        bench(path, args.repeat, table)
    emit([table])


if __name__ == "__main__":
    main()
