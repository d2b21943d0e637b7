#!/usr/bin/env python3
"""``diffmas run`` from two source trees side by side (prints its figures; not a test).

A before/after comparison of a change: each round runs the scenario from tree A and from
tree B — over processes and ``--inprocess``, recording and plots included — and the
oracle (``bench/oracle_run.py``) once; it prints the median wall time of each and its
ratio to the oracle's.  Tree A is typically an export of an earlier commit:

    git archive main | tar -x -C /tmp/main
    python -m bench.bench_ab /tmp/main . [--scenario scenarios/paper/grouping-4x4-mobile.toml] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def wall(cmd: list[str], root: Path) -> float:
    """Wall seconds of one whole process run with ``root`` first on the import path."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, cwd=root,
                          env=dict(os.environ, PYTHONPATH=str(root)), timeout=900)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} in {root} failed:\n{proc.stderr[-2000:]}")
    return elapsed


def run(root: Path, scenario: Path, *extra: str) -> float:
    with tempfile.TemporaryDirectory() as out:
        return wall([sys.executable, "-m", "diffmas", "run", str(scenario), *extra, "--out", out, "--quiet"], root)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="tree A (before)")
    ap.add_argument("b", type=Path, help="tree B (after)")
    ap.add_argument("--scenario", type=Path, default=HERE.parent / "scenarios" / "paper" / "grouping-4x4-mobile.toml")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    trees = {"A": a.a.resolve(), "B": a.b.resolve()}
    scenario = a.scenario.resolve()
    oracle = [sys.executable, str(HERE / "oracle_run.py"), str(scenario)]
    samples: dict[str, list[float]] = {}
    for _ in range(a.rounds):
        for mode, extra in (("processes", ()), ("--inprocess", ("--inprocess",))):
            for name, root in trees.items():
                samples.setdefault(f"{name} {mode}", []).append(run(root, scenario, *extra))
        samples.setdefault("oracle", []).append(wall(oracle, HERE.parent))
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[0]
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} cpus={os.cpu_count()} load(1 min)={load}")
    print(f"# A = {trees['A']}  B = {trees['B']}  scenario = {scenario.name}  rounds = {a.rounds}")
    ref = statistics.median(samples["oracle"])
    print(f"{'run':<16} {'median s':>9} {'/ oracle':>9}")
    for name, v in samples.items():
        print(f"{name:<16} {statistics.median(v):>9.2f} {statistics.median(v) / ref:>9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
