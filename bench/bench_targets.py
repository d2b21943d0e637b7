#!/usr/bin/env python3
"""The speed targets of ``diffmas``, each as a ratio measured side by side in one run
(prints its figures; not a test).

Every part runs its two (or three) measurements in interleaved rounds — A, B, A, B, … —
so a change in the machine's load hits both sides alike, and reports the median of each
side and the ratio of the medians:

  (a) start-up: ``python -m diffmas --help`` against ``python -c "import numpy"``, whole
      processes;
  (b) a paper run: ``diffmas run scenarios/paper/grouping-4x4-mobile.toml`` over
      processes, recording and plots included, against a whole-process run of the oracle
      (``bench/oracle_run.py`` → ``harness/oracle.py``) on the same scenario and integrator;
  (c) lockstep overhead at N = 16 and 81: a one-plant-step-per-tick run over processes
      minus the same run ``--inprocess`` (per tick), against the raw Zenoh barrier of
      ``bench/raw_barrier.py`` at the same N;
  (d) scale: 81 (``grouping-9x9-mobile``) and 400 (``scenarios/scale/grid-20x20.toml``)
      agent processes end to end against the same scenario ``--inprocess``.

    python -m bench.bench_targets [--parts a b c d] [--rounds 5] [--ticks 300] [--sizes 81 400]
                                  [--agents-per-process K ...]

With ``--agents-per-process K ...``, parts (c) and (d) also run each scenario with K robots'
agents hosted per process (``diffmas run --agents-per-process``), in the same rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PAPER = ROOT / "scenarios" / "paper"
SCALE = ROOT / "scenarios" / "scale" / "grid-20x20.toml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def wall(cmd: list[str], timeout: float = 900) -> float:
    """Wall seconds of one whole process, command start to exit; fails loudly."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False, env=ENV, capture_output=True, text=True, timeout=timeout)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return elapsed


def run(*args: str, timeout: float = 900) -> tuple[float, dict]:
    """``diffmas run ARGS`` as a user would run it; (wall s, metrics.json)."""
    with tempfile.TemporaryDirectory() as out:
        t = wall([sys.executable, "-m", "diffmas", "run", *args, "--out", out, "--quiet"], timeout)
        return t, json.loads((Path(out) / "metrics.json").read_text())


def interleaved(sides: dict[str, Callable[[], float]], rounds: int) -> dict[str, float]:
    """Median of each side over ``rounds`` interleaved rounds (one of each per round)."""
    samples: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(rounds):
        for name, fn in sides.items():
            samples[name].append(fn())
    return {k: statistics.median(v) for k, v in samples.items()}


def part_a(rounds: int) -> None:
    m = interleaved({"help": lambda: wall([sys.executable, "-m", "diffmas", "--help"]),
                     "numpy": lambda: wall([sys.executable, "-c", "import numpy"])}, rounds)
    print("# (a) start-up, whole process, median of interleaved rounds (target <= 1.5)")
    print(f"{'diffmas --help s':>17} {'import numpy s':>15} {'ratio':>6}")
    print(f"{m['help']:>17.3f} {m['numpy']:>15.3f} {m['help'] / m['numpy']:>6.2f}", flush=True)


def part_b(rounds: int) -> None:
    scenario = PAPER / "grouping-4x4-mobile.toml"
    oracle = [sys.executable, "-m", "bench.oracle_run", str(scenario)]
    m = interleaved({"diffmas": lambda: run(str(scenario))[0], "oracle": lambda: wall(oracle)}, rounds)
    print(f"# (b) {scenario.stem}, whole process, over processes with recording and plots,")
    print("#     against the oracle on the same scenario and integrator (target <= 2.0)")
    print(f"{'diffmas run s':>14} {'oracle s':>9} {'ratio':>6}")
    print(f"{m['diffmas']:>14.2f} {m['oracle']:>9.2f} {m['diffmas'] / m['oracle']:>6.2f}", flush=True)


def tick_sets(grid: int, ticks: int) -> list[str]:
    """``--set`` flags: ``grid``×``grid`` agents, ``ticks`` control ticks of one plant step
    each (control_period = dt = 2 ms) from t = 0, recorder off."""
    sets = [f"agents.grid={grid}", "agents.start_time=0.0", "agents.control_period=0.002",
            f"duration={ticks * 0.002:.3f}", "recorder.enabled=false"]
    return [a for s in sets for a in ("--set", s)]


def sim_per_tick(scenario: str, ticks: int, *args: str) -> float:
    """Simulation seconds per tick of ``diffmas run SCENARIO ARGS`` (metrics.json's wall_s.sim)."""
    return float(run(scenario, *args)[1]["wall_s"]["sim"]) / ticks


def hosting(k: int) -> list[str]:
    """The flags of the arm with ``k`` robots' agents per process (1: the default, none)."""
    return [] if k == 1 else ["--agents-per-process", str(k)]


def part_c(rounds: int, ticks: int, hosted: list[int]) -> None:
    from bench.raw_barrier import measure_barrier

    scenario = str(PAPER / "grouping-4x4-mobile.toml")
    print(f"# (c) lockstep overhead per tick, {ticks} ticks of one plant step, recorder off,")
    print("#     median of interleaved rounds (target lockstep/raw <= 1.5); K = robots per agent process")
    print(f"{'N':>4} {'K':>3} {'processes us':>13} {'in-process us':>14} {'lockstep us':>12} {'raw barrier us':>15} "
          f"{'lockstep/raw':>13}")
    for grid in (4, 9):
        sets = tick_sets(grid, ticks)
        arms: dict[str, Callable[[], float]] = {
            f"k{k}": partial(sim_per_tick, scenario, ticks, "--no-plots", *hosting(k), *sets) for k in [1, *hosted]}
        arms |= {"inproc": partial(sim_per_tick, scenario, ticks, "--no-plots", "--inprocess", *sets),
                 "raw": partial(measure_barrier, grid * grid, ticks)}
        m = interleaved(arms, rounds)
        for k in [1, *hosted]:
            lock = m[f"k{k}"] - m["inproc"]
            print(f"{grid * grid:>4} {k:>3} {m[f'k{k}'] * 1e6:>13.0f} {m['inproc'] * 1e6:>14.0f} {lock * 1e6:>12.0f} "
                  f"{m['raw'] * 1e6:>15.0f} {lock / m['raw']:>13.2f}", flush=True)


def part_d(rounds: int, sizes: list[int], hosted: list[int]) -> None:
    print("# (d) scale, whole process with recording and plots: agent processes against")
    print("#     --inprocess, median of interleaved rounds (targets 81: <= 1.3, 400: <= 1.5);")
    print("#     K = robots per agent process; start-up and sim of the arm's last round")
    print(f"{'N':>4} {'K':>3} {'processes s':>12} {'in-process s':>13} {'ratio':>6} {'start-up s':>11} {'sim s':>6}")
    for n, scenario in ((81, PAPER / "grouping-9x9-mobile.toml"), (400, SCALE)):
        if n not in sizes:
            continue
        last: dict[int, dict] = {}

        def procs(k: int, s: Path = scenario, keep: dict = last) -> float:
            t, keep[k] = run(str(s), *hosting(k))
            return t

        def inproc(s: Path = scenario) -> float:
            return run(str(s), "--inprocess")[0]

        arms: dict[str, Callable[[], float]] = {f"k{k}": partial(procs, k) for k in [1, *hosted]}
        m = interleaved(arms | {"inproc": inproc}, rounds)
        for k in [1, *hosted]:
            ws = last[k]["wall_s"]
            print(f"{n:>4} {k:>3} {m[f'k{k}']:>12.2f} {m['inproc']:>13.2f} {m[f'k{k}'] / m['inproc']:>6.2f} "
                  f"{ws['startup']:>11.2f} {ws['sim']:>6.2f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", choices="abcd", default=list("abcd"))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--sizes", type=int, nargs="+", choices=(81, 400), default=[81, 400], help="part (d)'s N")
    ap.add_argument("--agents-per-process", dest="hosted", type=int, nargs="*", default=[], metavar="K",
                    help="parts (c) and (d): also measure runs with K robots' agents per process")
    a = ap.parse_args()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            check=False, capture_output=True, text=True).stdout.strip()
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[0]
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} commit={commit} cpus={os.cpu_count()} "
          f"python={sys.version.split()[0]} load(1 min)={load}")
    print(f"# {' '.join([Path(sys.executable).name, *sys.argv])}")
    parts = {"a": lambda: part_a(a.rounds), "b": lambda: part_b(a.rounds),
             "c": lambda: part_c(a.rounds, a.ticks, a.hosted), "d": lambda: part_d(a.rounds, a.sizes, a.hosted)}
    for p in a.parts:
        parts[p]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
