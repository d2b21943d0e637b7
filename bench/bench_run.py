#!/usr/bin/env python3
"""End-to-end and per-tick benchmark of ``diffmas run`` (prints its figures; not a test).

In one run, on this machine:
  (a) wall time of ``diffmas run`` for the paper's 4×4 and 9×9 mobile scenarios, from
      the command's start to its exit (interpreter start, 16 / 81 agent processes,
      recording, metrics and plots included), best and median of --repeat runs;
  (b) the per-tick lockstep cost at N = 16 and 81 agent processes — a scenario with one
      plant step per control tick (control_period = dt), so a tick is the protocol:
      sensors + odometry out, beacons all-to-all, commands back — beside the raw Zenoh
      barrier of bench/raw_barrier.py (a coordinator publishes, N processes reply) at
      the same N, as a ratio measured in the same run.  The same scenario also runs
      ``--inprocess`` (one process, in-memory bus: the tick's computation and encoding
      without processes or Zenoh); the lockstep cost is the multi-process tick minus
      that, and the whole tick is shown against the raw barrier too.

    python -m bench.bench_run [--repeat 3] [--ticks 300]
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
from pathlib import Path

from bench.report import Table, emit

ROOT = Path(__file__).resolve().parent.parent

PAPER = ROOT / "scenarios" / "paper"


def diffmas(*args: str, timeout: float = 600) -> tuple[float, dict]:
    """Run the CLI as a user would; return (wall seconds, metrics.json)."""
    with tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "diffmas", "run", *args, "--out", out, "--quiet"],
                              env=env, capture_output=True, text=True, timeout=timeout)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"diffmas run {' '.join(args)} failed:\n{proc.stderr}")
        return wall, json.loads((Path(out) / "metrics.json").read_text())


def end_to_end(repeat: int) -> Table:
    table = Table(f"End to end: `diffmas run` wall time, command start to exit (best / median of {repeat})",
                  ["scenario", "best s", "median s", "start-up s", "simulation s", "agent processes"],
                  note="start-up and simulation: the best run's `wall_s` in metrics.json.")
    print("# (a) end to end: `diffmas run` wall time, command start to exit")
    print(f"{'scenario':<22} {'best s':>8} {'median s':>9} {'startup s':>10} {'sim s':>7} {'processes':>10}")
    for name in ("grouping-4x4-mobile", "grouping-9x9-mobile"):
        runs = [diffmas(str(PAPER / f"{name}.toml")) for _ in range(repeat)]
        walls = [w for w, _ in runs]
        best = min(runs, key=lambda r: r[0])[1]
        print(f"{name:<22} {min(walls):>8.2f} {statistics.median(walls):>9.2f} "
              f"{best['wall_s']['startup']:>10.2f} {best['wall_s']['sim']:>7.2f} {best['agent_processes']:>10}",
              flush=True)
        table.add(name, f"{min(walls):.2f}", f"{statistics.median(walls):.2f}", f"{best['wall_s']['startup']:.2f}",
                  f"{best['wall_s']['sim']:.2f}", best["agent_processes"])
    return table


PER_TICK_SCENARIO = PAPER / "grouping-4x4-mobile.toml"


def per_tick_sets(grid: int, ticks: int) -> list[str]:
    """``--set`` flags of the per-tick scenario: ``grid``×``grid`` agents, ``ticks`` control
    ticks of one plant step each (control_period = dt = 2 ms) from t = 0, recorder off."""
    sets = [f"agents.grid={grid}", "agents.start_time=0.0", "agents.control_period=0.002",
            f"duration={ticks * 0.002:.3f}", "recorder.enabled=false"]
    return [a for s in sets for a in ("--set", s)]


def per_tick(ticks: int) -> Table:
    from bench.raw_barrier import measure_barrier

    table = Table(f"Per-tick cost of the lockstep protocol ({ticks} ticks of one plant step each, recorder off)",
                  ["N agent processes", "diffmas ms/tick", "in-process ms/tick", "lockstep ms/tick",
                   "raw barrier ms/tick", "lockstep / raw", "diffmas / raw"],
                  note="diffmas: the multi-process run; in-process: the same nodes over the in-memory bus "
                       "(the computation); lockstep = diffmas − in-process; raw barrier: bench/raw_barrier.py "
                       "(a coordinator publishes, N forked processes reply), measured in the same run.")
    print(f"# (b) per-tick cost, {ticks} ticks of one plant step each, recorder off")
    print("#   diffmas: the multi-process run (plant, N agent processes, router over Zenoh);")
    print("#   in-process: the same nodes and messages over the in-memory bus in one process (the computation);")
    print("#   lockstep: diffmas - in-process, what the processes and Zenoh add to a tick;")
    print("#   raw barrier: bench/raw_barrier.py, a coordinator publishes and N processes reply")
    print(f"{'N':>4} {'diffmas us':>11} {'in-process us':>14} {'lockstep us':>12} {'raw barrier us':>15} "
          f"{'lockstep/raw':>13} {'diffmas/raw':>12}")
    for grid in (4, 9):
        n = grid * grid
        sets = per_tick_sets(grid, ticks)
        _, m = diffmas(str(PER_TICK_SCENARIO), "--no-plots", *sets)
        ours = m["wall_s"]["sim"] / ticks
        _, mi = diffmas(str(PER_TICK_SCENARIO), "--no-plots", "--inprocess", *sets)
        alone = mi["wall_s"]["sim"] / ticks
        raw = measure_barrier(n, ticks)
        lock = ours - alone
        print(f"{n:>4} {ours * 1e6:>11.0f} {alone * 1e6:>14.0f} {lock * 1e6:>12.0f} {raw * 1e6:>15.0f} "
              f"{lock / raw:>13.2f} {ours / raw:>12.2f}", flush=True)
        table.add(n, f"{ours * 1e3:.2f}", f"{alone * 1e3:.2f}", f"{lock * 1e3:.2f}", f"{raw * 1e3:.2f}",
                  f"{lock / raw:.2f}", f"{ours / raw:.2f}")
    return table


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=300)
    a = ap.parse_args()
    print(f"# cpus={os.cpu_count()} python={sys.version.split()[0]}")
    emit([end_to_end(a.repeat), per_tick(a.ticks)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
