#!/usr/bin/env python3
"""Wall time of `diffmas sweep` (prints its figures; not a test).

Runs the sweep as a user would -- ``python -m diffmas sweep SWEEP --out TMP --jobs J
--quiet``, from the command's start to its exit (interpreter start, every run's processes,
recording, metrics, per-run and comparison plots included) -- for each ``--jobs`` value,
``--repeat`` times, alternating the order so that a drift in the machine's load does not
favour one setting. Prints each sweep's wall time, the CPU time of the whole process tree
and the load average when it started; then best and median per setting, the speed-up of
running several scenarios at once, whether the sweep met its 2-minute budget, and each
grouping's wall time against the paper's Table I (510-615 s) from a one-at-a-time sweep.

With ``--agents-per-process K``, the second arm is this tree's sweep with its runs'
agents hosted K per process (``diffmas sweep --agents-per-process K``), and the ratios
are of the default over it.

With ``--other TREE`` (a checkout of another commit, e.g. ``git archive C | tar -x -C
/tmp/c``), every sweep runs from this tree and from the other one after the other (which
goes first alternating run by run), each with its own tree on ``PYTHONPATH``, on the same
sweep file; it adds each setting's median wall and CPU time of the two trees and their
ratios (this tree over the other).

    python -m bench.bench_sweep [--sweep scenarios/paper/grouping.toml] [--jobs 1 2] [--repeat 2]
                                [--other TREE | --agents-per-process K]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.report import Table, emit

ROOT = Path(__file__).resolve().parent.parent

BUDGET_S = 120.0


def one_sweep(sweep: str, jobs: int, extra: list[str], tree: Path = ROOT) -> dict:
    """One ``diffmas sweep`` of ``tree`` as a whole process: its wall and CPU seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        env = dict(os.environ, PYTHONPATH=str(tree))
        load = os.getloadavg()[0]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "diffmas", "sweep", sweep, "--out", str(out), "--jobs",
                               str(jobs), "--quiet", *extra], env=env, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            raise SystemExit(f"diffmas sweep --jobs {jobs} of {tree} failed:\n{proc.stderr}")
        table = json.loads((out / "table.json").read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"jobs": jobs, "wall": wall, "cpu": cpu, "load": load, "table": table, "tree": tree}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", default=str(ROOT / "scenarios" / "paper" / "grouping.toml"))
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--inprocess", action="store_true", help="pass --inprocess to the sweep")
    ap.add_argument("--other", type=Path, default=None,
                    help="a checkout of another commit: each sweep also runs from it, alternately with this tree")
    ap.add_argument("--agents-per-process", dest="hosted", type=int, default=None, metavar="K",
                    help="instead of --other: each sweep also runs with --agents-per-process K, alternately")
    a = ap.parse_args()
    if a.other is not None and a.hosted is not None:
        ap.error("--other and --agents-per-process: one comparison at a time")
    extra = ["--inprocess"] if a.inprocess else []
    other = a.other.resolve() if a.other is not None else None
    hosted = ["--agents-per-process", str(a.hosted)] if a.hosted is not None else []
    # The arms as (tree, the sweep's extra flags): this tree, and another tree or this
    # tree with its agents hosted K per process.
    mine_arm = (ROOT, extra)
    second = (other, extra) if other is not None else (ROOT, extra + hosted) if hosted else None
    print(f"# diffmas sweep {Path(a.sweep).name}: wall time, command start to exit ({os.cpu_count()} CPUs)")
    print(f"{'repeat':>6} {'jobs':>5} {'wall s':>8} {'cpu s':>8} {'load1':>6}  MAD / max vs Table III")
    runs: list[dict] = []
    others: list[dict] = []
    turn = 0
    for r in range(a.repeat):
        order = a.jobs if r % 2 == 0 else list(reversed(a.jobs))
        for jobs in order:
            arms = [mine_arm] if second is None else [mine_arm, second] if turn % 2 == 0 else [second, mine_arm]
            turn += 1
            for arm in arms:
                res = one_sweep(a.sweep, jobs, arm[1], arm[0])
                (runs if arm is mine_arm else others).append(res)
                s = res["table"].get("summary")
                dev = f"{s['mad']:.2f} / {s['max_abs_deviation']:.2f}" if s and s["mad"] is not None else ""
                label = "" if second is None else f"  {arm[0]} {' '.join(arm[1])}"
                print(f"{r + 1:>6} {jobs:>5} {res['wall']:>8.1f} {res['cpu']:>8.1f} {res['load']:>6.1f}  {dev}{label}",
                      flush=True)
    print()
    print(f"{'jobs':>5} {'best s':>8} {'median s':>9} {'cpu s (median)':>15}")
    walltable = Table(f"`diffmas sweep {Path(a.sweep).name}` wall time, command start to exit ({a.repeat} "
                      f"run{'s' if a.repeat > 1 else ''} per setting, alternated)",
                      ["--jobs", "best s", "median s", "CPU s (median)", "load at start (median)"],
                      note="CPU: the whole process tree's user + system time.")
    best: dict[int, float] = {}
    for jobs in a.jobs:
        walls = [x["wall"] for x in runs if x["jobs"] == jobs]
        cpus = [x["cpu"] for x in runs if x["jobs"] == jobs]
        best[jobs] = min(walls)
        print(f"{jobs:>5} {min(walls):>8.1f} {statistics.median(walls):>9.1f} {statistics.median(cpus):>15.1f}")
        walltable.add(jobs, f"{min(walls):.1f}", f"{statistics.median(walls):.1f}", f"{statistics.median(cpus):.1f}",
                      f"{statistics.median(x['load'] for x in runs if x['jobs'] == jobs):.1f}")
    if 1 in best and len(best) > 1:
        for jobs in a.jobs:
            if jobs != 1:
                print(f"speed-up of --jobs {jobs} over --jobs 1 (best of each): {best[1] / best[jobs]:.2f}x")
    fastest = min(best, key=lambda jobs: best[jobs])
    verdict = "within" if best[fastest] <= BUDGET_S else "OVER"
    print(f"sweep wall time: {best[fastest]:.1f} s with --jobs {fastest} "
          f"({verdict} the {BUDGET_S:.0f} s budget)")
    ones = [x for x in runs if x["jobs"] == 1] or runs
    table = min(ones, key=lambda x: x["wall"])["table"]
    print()
    print(f"# Table I counterpart: wall time per grouping (each run's wall_s.total, --jobs {ones[0]['jobs']})")
    print(f"{'row':<12} {'agents':>6} {'here s':>8} {'paper s':>8}")
    paper = {k: v["paper_wall_s"] for k, v in table.get("table_i", {}).items()}
    table_i = Table(f"Table I counterpart: wall time per grouping (each run's wall_s.total, --jobs {ones[0]['jobs']})",
                    ["row", "agents", "diffmas s", "paper s"])
    for label, row in table["rows"].items():
        ref = f"{paper[label]:>8.0f}" if label in paper else f"{'':>8}"
        print(f"{label:<12} {row['n_agents']:>6} {row.get('wall_s', float('nan')):>8.2f} {ref}")
        table_i.add(label, row["n_agents"], f"{row.get('wall_s', float('nan')):.2f}",
                    f"{paper[label]:.0f}" if label in paper else "")
    tables = [walltable, table_i]
    if second is not None:
        them = other if other is not None else " ".join(hosted)
        side = Table(f"This tree beside {them} (median of {a.repeat} alternated sweeps each)",
                     ["--jobs", "this wall s", "other wall s", "wall ratio", "this CPU s", "other CPU s", "CPU ratio"],
                     note="ratio: this tree over the other; CPU: the whole process tree's user + system time.")
        for jobs in a.jobs:
            mine = [x for x in runs if x["jobs"] == jobs]
            theirs = [x for x in others if x["jobs"] == jobs]
            w = [statistics.median(x["wall"] for x in xs) for xs in (mine, theirs)]
            c = [statistics.median(x["cpu"] for x in xs) for xs in (mine, theirs)]
            print(f"--jobs {jobs}: wall {w[0]:.1f} s vs {w[1]:.1f} s ({w[0] / w[1]:.2f}x), "
                  f"cpu {c[0]:.1f} s vs {c[1]:.1f} s ({c[0] / c[1]:.2f}x)")
            side.add(jobs, f"{w[0]:.1f}", f"{w[1]:.1f}", f"{w[0] / w[1]:.2f}", f"{c[0]:.1f}", f"{c[1]:.1f}",
                     f"{c[0] / c[1]:.2f}")
        tables.append(side)
    emit(tables)
    return 0


if __name__ == "__main__":
    sys.exit(main())
