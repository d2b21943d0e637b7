#!/usr/bin/env python3
"""Per-run overhead of `diffmas sweep --cluster` over the local sweep (prints figures; not a test).

In one run: the sweep (default the paper's grouping study, all nine runs) on this machine
(``--jobs 2``, runs forked from the sweep) and on a two-worker Dask cluster on loopback
(a ``dask scheduler`` and two ``dask worker --nworkers 1 --nthreads 1`` processes started
here, as docs/sweeps.md has a user start them), each as a user would run it, alternating
which goes first over ``--repeat`` rounds. For every run it prints the run's wall time as
each sweep saw it (local: fork to commit; cluster: the task's start on its worker to the
outputs written back on the client), the run's own ``wall_s.total`` (what ``diffmas run``
measures of itself) and the difference between the two: the cost of carrying the run,
beyond the run itself. The overhead of going through Dask is the cluster's carrying cost
less the local one (a fresh ``diffmas run`` process, its imports, the task and the bytes
sent back, against a fork of the warm sweep), as a ratio of the local run's wall time;
target <= 5 %. It also checks that both tables are equal to 1e-9.

    python -m bench.bench_sweep_cluster [--sweep scenarios/paper/grouping.toml] [--repeat 1] [--no-plots]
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

from harness.daskprocs import DaskProcs
from harness.sweepfiles import assert_rows_equal, rows

ROOT = Path(__file__).resolve().parent.parent

TARGET = 0.05


def sweep(path: str, out: Path, extra: list[str]) -> tuple[float, dict, dict[str, dict]]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "diffmas", "sweep", path, "--out", str(out), "--quiet", *extra],
                          env=env, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"diffmas sweep {' '.join(extra)} failed:\n{proc.stderr}")
    table = json.loads((out / "table.json").read_text())
    metrics = {name: json.loads((out / "runs" / name / "metrics.json").read_text())
               for name in table["wall"]["per_run_s"]}
    return wall, table, metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", default=str(ROOT / "scenarios" / "paper" / "grouping.toml"))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-plots", action="store_true", help="pass --no-plots to both sweeps")
    a = ap.parse_args()
    extra = ["--no-plots"] if a.no_plots else []
    with tempfile.TemporaryDirectory() as tmp:
        procs = DaskProcs(Path(tmp) / "dask")
        try:
            procs.scheduler()
            procs.worker("w1")
            procs.worker("w2")
            procs.wait_workers(2)
            print(f"# diffmas sweep {Path(a.sweep).name}: local --jobs 2 vs a two-worker Dask cluster on loopback "
                  f"({os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f})")
            results: dict[str, list] = {"local": [], "cluster": []}
            for r in range(a.repeat):
                order = ["local", "cluster"] if r % 2 == 0 else ["cluster", "local"]
                for how in order:
                    out = Path(tmp) / f"{how}{r}"
                    args = ["--jobs", "2"] if how == "local" else ["--cluster", procs.address]
                    results[how].append(sweep(a.sweep, out, args + extra))
                    print(f"round {r + 1} {how:>7}: {results[how][-1][0]:7.1f} s command wall", flush=True)
        finally:
            procs.stop()
    assert_rows_equal(rows(results["cluster"][0][1]), rows(results["local"][0][1]))
    print("tables equal to 1e-9: yes")
    print()
    print(f"{'run':<14} {'local s':>8} {'own s':>7} {'carry s':>8} | {'cluster s':>9} {'own s':>7} {'carry s':>8} "
          f"| {'dask s':>7} {'ratio':>7}")
    ratios, overheads, local_walls = [], [], []
    for name in results["local"][0][1]["wall"]["per_run_s"]:
        lw = statistics.median(t["wall"]["per_run_s"][name] for _, t, _ in results["local"])
        lown = statistics.median(m[name]["wall_s"]["total"] for _, _, m in results["local"])
        cw = statistics.median(t["wall"]["per_run_s"][name] for _, t, _ in results["cluster"])
        cown = statistics.median(m[name]["wall_s"]["total"] for _, _, m in results["cluster"])
        over = (cw - cown) - (lw - lown)
        ratios.append(over / lw)
        overheads.append(over)
        local_walls.append(lw)
        print(f"{name:<14} {lw:8.2f} {lown:7.2f} {lw - lown:8.2f} | {cw:9.2f} {cown:7.2f} {cw - cown:8.2f} "
              f"| {over:7.2f} {100 * over / lw:6.1f}%")
    total = sum(overheads) / sum(local_walls)
    print()
    print(f"Dask overhead per run: median {statistics.median(overheads):.2f} s, "
          f"{100 * statistics.median(ratios):.1f} % of the run's local wall time (median over runs); "
          f"all runs together {100 * total:.1f} % ({'within' if total <= TARGET else 'OVER'} the "
          f"{100 * TARGET:.0f} % target)")
    lw_sweep = statistics.median(x[1]["wall"]["total_s"] for x in results["local"])
    cw_sweep = statistics.median(x[1]["wall"]["total_s"] for x in results["cluster"])
    print(f"sweep wall (table.json wall.total_s): local {lw_sweep:.1f} s, cluster {cw_sweep:.1f} s "
          f"({cw_sweep / lw_sweep:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
