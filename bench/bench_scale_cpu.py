#!/usr/bin/env python3
"""Where a many-process run's time and CPU go, from two source trees side by side
(prints its figures; not a test).

Each round runs ``diffmas run SCENARIO --quiet --no-plots`` (recording on, as the scenario
says) from tree A, then from tree B, and reads back:

- the wall seconds of ``metrics.json``'s ``wall_s``: start-up (fork → every node ready),
  simulation, and the whole command;
- the CPU seconds of each kind of process: every node prints its own at exit
  (``DIFFMAS_RUSAGE=1``, :func:`diffmas.bus.runner.serve`), and the launcher's is what is left of
  the whole run's (this process's ``RUSAGE_CHILDREN``, which holds every descendant the
  launcher reaped) once the nodes' are taken away.

CPU seconds move much less with the machine's load than wall seconds do, so on a shared
machine they are what shows a change; the medians of the rounds are printed.

    git archive main | tar -x -C /tmp/main
    python -m bench.bench_scale_cpu /tmp/main . [--scenario scenarios/scale/grid-20x20.toml] [--rounds 2] [--inprocess]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUSAGE = re.compile(r"^RUSAGE (\w+) \S+ user=([\d.]+) sys=([\d.]+)", re.M)
KINDS = ("launcher", "agent", "plant", "router", "recorder")


def children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def one_run(root: Path, scenario: Path, *extra: str) -> dict[str, float]:
    """Wall seconds by phase and CPU seconds by kind of process of one run from ``root``."""
    env = dict(os.environ, PYTHONPATH=str(root), DIFFMAS_RUSAGE="1")
    with tempfile.TemporaryDirectory() as out:
        before = children_cpu()
        proc = subprocess.run([sys.executable, "-m", "diffmas", "run", str(scenario.resolve()), "--out", out,
                               "--quiet", "--no-plots", *extra], check=False, capture_output=True, text=True, cwd=root,
                              env=env, timeout=900)
        total = children_cpu() - before
        if proc.returncode != 0:
            raise SystemExit(f"{root}: diffmas run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        wall = json.loads((Path(out) / "metrics.json").read_text())["wall_s"]
    cpu: dict[str, float] = defaultdict(float)
    for kind, user, system in RUSAGE.findall(proc.stderr):
        cpu[kind] += float(user) + float(system)
    cpu["launcher"] = total - sum(cpu.values())
    return {"startup": wall["startup"], "sim": wall["sim"], "total": wall["total"],
            **{f"cpu {k}": cpu.get(k, 0.0) for k in KINDS}, "cpu all": total}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="tree A (before)")
    ap.add_argument("b", type=Path, help="tree B (after)")
    ap.add_argument("--scenario", type=Path, default=HERE.parent / "scenarios" / "scale" / "grid-20x20.toml")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--inprocess", action="store_true", help="also tree B --inprocess (all its CPU is the launcher's)")
    a = ap.parse_args()
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[0]
    print(f"# {a.scenario.name}, {a.rounds} round(s), A = {a.a}, B = {a.b}, load(1 min) = {load}")
    sides = [("A", a.a, ()), ("B", a.b, ())] + ([("B --inprocess", a.b, ("--inprocess",))] if a.inprocess else [])
    runs: dict[str, list[dict[str, float]]] = {side: [] for side, _, _ in sides}
    for _ in range(a.rounds):
        for side, root, extra in sides:
            runs[side].append(one_run(root.resolve(), a.scenario, *extra))
    cols = list(runs["A"][0])
    print("| tree | " + " | ".join(f"{c} s" for c in cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for side in runs:
        med = [statistics.median(r[c] for r in runs[side]) for c in cols]
        print(f"| {side} | " + " | ".join(f"{v:.2f}" for v in med) + " |")
    with open("/proc/loadavg") as fh:
        print(f"# load(1 min) at the end = {fh.read().split()[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
