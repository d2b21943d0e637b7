#!/usr/bin/env python3
"""Where a many-process run's start-up and end go, phase by phase (prints its figures;
not a test).

Each round runs ``diffmas run SCENARIO --quiet`` (recorded and plotted as the scenario
says) with ``DIFFMAS_MARKS=1``: the launcher, ``diffmas run``, the plot worker and every node write a mark
with the machine's monotonic clock as they pass each step (:func:`diffmas.bus.runner.mark`). The
table gives, for each step, when it was passed (s from the command's start) and the time
since the step before; for the nodes' steps, when the first and the last node passed it.
Medians over the rounds.

    python -m bench.bench_scale_phases [--scenario scenarios/scale/grid-20x20.toml] [--rounds 3] [--no-plots]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from bench.report import Table, emit

ROOT = Path(__file__).resolve().parent.parent

STEPS: tuple[tuple[str, str], ...] = (
    ("run.t0", "diffmas run entered (imports, scenario checked)"),
    ("launch.fork", "launcher: first fork"),
    ("first node.serve", "first child running"),
    ("launch.forked", "launcher: last fork done"),
    ("last node.serve", "last child running"),
    ("launch.open", "launcher's session open"),
    ("last node.open", "last child's session open"),
    ("last node.ready", "last node declared ready"),
    ("launch.ready", "launcher: every node ready, Start sent"),
    ("plots.ready", "plot worker: matplotlib imported"),
    ("launch.done", "launcher: the plant's Done seen"),
    ("launch.complete", "launcher: the result complete, the plots' metrics handed over"),
    ("plots.draw", "plot worker: drawing"),
    ("launch.reports", "launcher: every status sample and report in"),
    ("launch.recorded", "launcher: the recorder has exited"),
    ("first node.end", "first node out of its loop (Shutdown)"),
    ("last node.end", "last node out of its loop"),
    ("last node.closed", "last node's session closed"),
    ("launch.reaped", "launcher: every node reaped"),
    ("launch.closed", "launcher's session closed"),
    ("launch.router", "launcher: the router reaped"),
    ("run.launched", "diffmas run: launch returned"),
    ("run.metrics", "metrics computed"),
    ("run.plots", "plots drawn"),
    ("run.written", "metrics.json written"),
    ("exit", "the command has exited"),
)


CPU_STEPS = (("fork → serve", None, "serve"), ("session open", "serve", "open"), ("node built", "open", "node"),
             ("node → ready", "node", "ready"),
             ("close session", "close", "closed"))
"""A node's CPU between two of its marks (None: from its fork, where its CPU count starts)."""


def one_run(scenario: Path, extra: list[str]) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """(step → s since the command's start, node kind → CPU step → CPU s summed over the
    nodes of that kind); the launcher's fork loop is the kind "launcher"."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), DIFFMAS_MARKS="1")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "diffmas", "run", str(scenario), "--out", out, "--quiet",
                               *extra], check=False, capture_output=True, text=True, env=env, timeout=900)
        t_exit = time.monotonic()
    if proc.returncode != 0:
        raise SystemExit(f"diffmas run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    at: dict[str, float] = {"exit": t_exit - t0}
    nodes: dict[str, list[float]] = defaultdict(list)
    cpu_at: dict[tuple[str, str], dict[str, float]] = defaultdict(dict)  # (role, pid) → step → CPU s
    for line in proc.stderr.splitlines():
        if not line.startswith("MARK "):
            continue
        _, what, pid, t, used = line.split()[:5]
        s = float(t) - t0
        if what.startswith(("launch.", "run.", "plots.")):
            at[what] = s
            cpu_at[("launcher", pid)][what] = float(used)
            continue
        role, step = what.split(".")
        nodes[step].append(s)
        cpu_at[(role, pid)][step] = float(used)
    for step, times in nodes.items():
        at[f"first node.{step}"] = min(times)
        at[f"last node.{step}"] = max(times)
    cpu: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for (role, _), c in cpu_at.items():
        if role == "launcher":
            if "launch.fork" in c and "launch.forked" in c:
                cpu[role]["fork loop"] += c["launch.forked"] - c["launch.fork"]
            continue
        for name, a, b in CPU_STEPS:
            if b in c and (a is None or a in c):
                cpu[role][name] += c[b] - (c[a] if a is not None else 0.0)
    return at, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "scale" / "grid-20x20.toml")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-plots", action="store_true")
    a = ap.parse_args()
    runs = [one_run(a.scenario.resolve(), ["--no-plots"] if a.no_plots else []) for _ in range(a.rounds)]
    steps = Table(f"{a.scenario.stem}: the steps of one run (median of {a.rounds})",
                  ["step", "at s", "since the step before s"], note="s from the command's start")
    prev = 0.0
    for key, label in STEPS:
        vals = [r[0][key] for r in runs if key in r[0]]
        if vals:
            v = statistics.median(vals)
            steps.add(f"{label} (`{key}`)", f"{v:.2f}", f"{v - prev:+.2f}")
            prev = v
    names = ["fork loop", *(n for n, _, _ in CPU_STEPS)]
    cpu = Table(f"{a.scenario.stem}: CPU by kind of process and step (median of {a.rounds})",
                ["kind", *(f"{n} s" for n in names)], note="CPU s summed over the processes of each kind")
    for k in sorted({k for _, c in runs for k in c}):
        cpu.add(k, *(f"{statistics.median(c[k].get(n, 0.0) for _, c in runs if k in c):.2f}" for n in names))
    emit([steps, cpu])
    return 0


if __name__ == "__main__":
    sys.exit(main())
