#!/usr/bin/env python3
"""The scale curve of ``diffmas run`` (prints its figures; not a test; issue 7 item 1).

For N = n × n agent processes (default n = 2, 4, 9, 14, 20, i.e. N = 4 … 400) it runs
``scenarios/scale/grid-20x20.toml`` (range-limited radios, recorder on) with the grid set
to n and the radio scaled to the grid's spacing s = 1 / (n + 1) — range 3.15 s, search from
1.05 s in steps of 0.525 s, the file's values at n = 20 — and the spray gain 320 / n²
(Table II's equal total resource).  It prints per N:

  * wall: ``diffmas run`` from command start to exit (interpreter, forks, recording,
    metrics and plots included), with the launcher's start-up (fork → every node ready)
    and simulation parts from metrics.json;
  * per tick: the simulation time per control tick (100 plant steps each), and the
    lockstep cost of one tick in a one-step-per-tick run (control period = dt, recorder
    off; as in bench_run.py);
  * memory: PSS (proportional set size, /proc/PID/smaps_rollup) of the agent processes —
    mean and max — and of the plant and the router, sampled in a separate run while
    every process is up (sampling 400 processes costs CPU, so it never overlaps a timed run).

Children are told apart by fork order: the launcher forks router, plant, the N agents,
then the recorder (diffmas/runs/launcher.py).

    python -m bench.bench_scale [--grids 2 4 9 14 20] [--ticks 50] [--no-memory]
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

SCALE = ROOT / "scenarios" / "scale" / "grid-20x20.toml"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def scenario_sets(grid: int) -> list[str]:
    """``--set`` arguments for an n × n grid with the radio scaled to its spacing."""
    s = 1.0 / (grid + 1)
    values = {"agents.grid": grid, "agents.spray_gain": 320.0 / grid ** 2, "comm.range": 3.15 * s,
              "comm.search_start": 1.05 * s, "comm.search_step": 0.525 * s}
    return [a for k, v in values.items() for a in ("--set", f"{k}={v!r}")]


def _children(ppid: int) -> list[int]:
    """Live children of ``ppid`` in fork order (start time, then pid)."""
    kids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(f[1]) == ppid:
            kids.append((int(f[19]), int(d)))
    return [pid for _, pid in sorted(kids)]


def _pss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def run(args: list[str], timeout: float, n_agents: int | None = None) -> tuple[float, dict, dict]:
    """``diffmas run ARGS``; return (wall s, metrics.json, memory).  With ``n_agents`` the
    launcher's children are sampled (every 0.5 s) once all of them are up: memory holds the
    largest PSS seen per role, in MiB."""
    with tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "diffmas", "run", *args, "--out", out, "--quiet"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        peak: dict[int, int] = {}
        roles: dict[int, str] = {}
        end = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < end:
            if n_agents is not None:
                kids = _children(proc.pid)
                if len(kids) >= n_agents + 2:  # router, plant and every agent forked
                    for k, pid in enumerate(kids):
                        roles.setdefault(pid, "router" if k == 0 else "plant" if k == 1
                                         else "agent" if k < n_agents + 2 else "recorder")
                        kb = _pss_kb(pid)
                        if kb is not None:
                            peak[pid] = max(peak.get(pid, 0), kb)
            time.sleep(0.5)
        if proc.poll() is None:
            proc.kill()  # our own child, by its handle
            proc.wait()
            raise SystemExit(f"diffmas run {' '.join(args)} did not finish within {timeout:.0f} s")
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"diffmas run {' '.join(args)} failed:\n{proc.stderr.read() if proc.stderr else ''}")
        metrics = json.loads((Path(out) / "metrics.json").read_text())
    memory: dict[str, list[float]] = {}
    for pid, kb in peak.items():
        memory.setdefault(roles[pid], []).append(kb / 1024)
    return wall, metrics, memory


def per_tick(grid: int, ticks: int) -> float:
    """Seconds per lockstep tick of one plant step (control period = dt), recorder off."""
    sets = scenario_sets(grid) + [a for s in ("agents.start_time=0.0", "agents.control_period=0.002",
                                              f"duration={ticks * 0.002:.3f}", "recorder.enabled=false")
                                  for a in ("--set", s)]
    _, m, _ = run([str(SCALE), "--no-plots", *sets], timeout=600)
    return m["wall_s"]["sim"] / ticks


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[2, 4, 9, 14, 20])
    ap.add_argument("--ticks", type=int, default=50, help="ticks of the one-step-per-tick run")
    ap.add_argument("--no-memory", action="store_true", help="skip the memory-sampling runs")
    a = ap.parse_args()
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[0]
    print(f"# cpus={os.cpu_count()} python={sys.version.split()[0]} load(1 min)={load} scenario={SCALE.name}")
    print(f"{'N':>4} {'wall s':>7} {'start-up s':>10} {'sim s':>6} {'s/tick':>7} {'lockstep ms/tick':>16} "
          f"{'agent PSS MiB':>13} {'max':>5} {'plant':>6} {'router':>6}  certified")
    table = Table(f"Scale: `diffmas run {SCALE.relative_to(ROOT)}` with n × n agent processes",
                  ["N", "wall s", "start-up s", "simulation s", "s per control tick", "lockstep ms/tick",
                   "PSS per agent MiB (mean / max)", "plant PSS MiB", "router PSS MiB", "certified"],
                  note=f"per control tick: 100 plant steps; lockstep: one plant step per tick, recorder off, "
                       f"{a.ticks} ticks; PSS from /proc/PID/smaps_rollup in a separate run.")
    for grid in a.grids:
        n = grid * grid
        wall, m, _ = run([str(SCALE), *scenario_sets(grid)], timeout=600)
        ticks = m["comm"]["agent_ticks"] / max(n, 1)
        step = per_tick(grid, a.ticks)
        mem = {} if a.no_memory else run([str(SCALE), "--no-plots", *scenario_sets(grid)], 600, n_agents=n)[2]
        agent = mem.get("agent", [])
        col = {role: f"{max(mem[role]):>6.1f}" if role in mem else f"{'-':>6}" for role in ("plant", "router")}
        print(f"{n:>4} {wall:>7.2f} {m['wall_s']['startup']:>10.2f} {m['wall_s']['sim']:>6.2f} "
              f"{m['wall_s']['sim'] / ticks:>7.3f} {step * 1e3:>16.1f} "
              f"{(statistics.mean(agent) if agent else float('nan')):>13.1f} "
              f"{(max(agent) if agent else float('nan')):>5.1f} {col['plant']} {col['router']}  "
              f"{m['comm']['certification_rate']:.3f}", flush=True)
        table.add(n, f"{wall:.2f}", f"{m['wall_s']['startup']:.2f}", f"{m['wall_s']['sim']:.2f}",
                  f"{m['wall_s']['sim'] / ticks:.3f}", f"{step * 1e3:.1f}",
                  f"{statistics.mean(agent):.1f} / {max(agent):.1f}" if agent else "-",
                  f"{max(mem['plant']):.1f}" if "plant" in mem else "-",
                  f"{max(mem['router']):.1f}" if "router" in mem else "-", f"{m['comm']['certification_rate']:.3f}")
        if m["agent_processes"] != n:
            raise SystemExit(f"expected {n} agent processes, metrics.json says {m['agent_processes']}")
    emit([table])
    return 0


if __name__ == "__main__":
    sys.exit(main())
