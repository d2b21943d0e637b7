#!/usr/bin/env python3
"""Where a lockstep tick's CPU goes, for this tree and another side by side (not a test).

CPU time (user + system) is far less sensitive than wall time to a machine shared with
other jobs, so each part measures CPU; each runs once per tree per round, the trees
alternating, and the best (parts a, b) or median (part c) round is shown:

(a) **publish and handle**, in one process, N = 81 (``grouping-9x9-mobile``, broadcast):
    the plant's ``open_tick`` (the tick's messages built and encoded, onto a bus that
    only keeps them), and one agent's handling of the messages of its tick (decode,
    neighbours, its controller, the command): min over 60 ticks / 200 repetitions.
(b) **marginal CPU per tick of a whole run**: ``diffmas run`` with 100 and with 300
    ticks of one plant step (recorder off, no plots), over processes and ``--inprocess``;
    (CPU(300) − CPU(100)) / 200 of every process of the run (``RUSAGE_CHILDREN``): what
    one more tick costs the machine, start-up excluded.  Over processes − in-process is
    the lockstep protocol's CPU (messages, wake-ups, Zenoh, the router).
(c) **the recorder**: ``diffmas run grouping-9x9-mobile`` recorded: ``run.mcap``'s size
    and the recorder process's CPU (found as the child holding ``run.mcap`` open,
    sampled every 50 ms).
(d) **warm and cold caches**, in one process, N = 16 and 81 (``grouping-4x4-mobile``,
    ``grouping-9x9-mobile``, one plant step per tick from t = 0): one agent's handling of
    its tick message, the plant's ``open_tick``, its accounting of the tick before
    (``account``: sent after the next tick is opened) and the barrier's completion, each timed
    (thread CPU) back to back ("warm") and with 64 MB swept through the caches before the
    call ("cold": what a process that shares two cores with N + 2 others finds when it
    wakes), ticks alternating; and the calls one steady-state tick makes.  Over processes
    every node pays the cold figure; in one process the same code runs warm, so the
    lockstep difference of (b) and of ``bench_targets.py --parts c`` counts the gap N times
    per tick.

    python -m bench.bench_tick_cpu --other /tmp/main [--parts a b c d] [--rounds 3] [--ticks 100]

``--other`` is a checkout of another commit (e.g. ``git worktree add /tmp/main main``);
each tree's code runs with its own ``PYTHONPATH``.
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

_KEEP = r'''
import sys, time
import numpy as np
from diffmas.bus.keys import Keys
from diffmas.runs.assembly import assemble
from diffmas.scenario.root import load_scenario

keys = Keys("cpu")


class Keep:
    """A bus that keeps what is published and the handlers subscribed."""

    def __init__(self):
        self.sent, self.handlers = [], {}

    def publish(self, key, payload, t=None):
        self.sent.append((key, payload))

    def subscribe(self, key, handler):
        self.handlers[key] = handler

    def watch_tokens(self, key, handler):
        pass

    def unsubscribe(self, key, handler):
        pass

    def declare_token(self, key):
        pass


'''

_PUBLISH = _KEEP + r'''
a = assemble(load_scenario(sys.argv[1] + "/scenarios/paper/grouping-9x9-mobile.toml", ["duration=12.4"]))
bus = Keep()
plant = a.plant_node(bus, keys, expect=set())
cpu = []
for _ in range(60):
    bus.sent.clear()
    t0 = time.process_time()
    plant.open_tick()
    cpu.append(time.process_time() - t0)
tick = list(bus.sent)
agent_cpu = []
for _ in range(200):
    sub = Keep()
    a.agent_node(sub, keys, 5)
    mine = [(k, p) for k, p in tick if k in sub.handlers]
    t0 = time.process_time()
    for k, p in mine:
        sub.handlers[k](k, p)
    agent_cpu.append(time.process_time() - t0)
    assert len(sub.sent) == 1  # its command
print(min(cpu), sum(len(p) for _, p in tick), min(agent_cpu), len(mine), sum(len(p) for _, p in mine))
'''


_COLD = _KEEP + r'''
import json
import os
from statistics import median

junk = np.ones(64 << 20 >> 3)  # 64 MB: twice the last-level cache
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core: the sweep and the call share its caches


def sweep():
    """Push the run's code and data out of the caches, as N + 2 other processes would."""
    junk.__iadd__(1.0)


def calls(fn, *args):
    """(Python calls, calls of C functions) made by ``fn(*args)`` (numpy's operators and
    ufuncs called directly are not C functions here: the count is a lower bound)."""
    n = [0, 0]

    def count(frame, event, arg):
        if event in ("call", "c_call"):
            n[event == "c_call"] += 1

    sys.setprofile(count)
    try:
        fn(*args)
    finally:
        sys.setprofile(None)
    return n[0], n[1] - 1  # less setprofile itself


out = {}
for n, name in ((16, "grouping-4x4-mobile"), (81, "grouping-9x9-mobile")):
    ticks = int(sys.argv[2])
    a = assemble(load_scenario(f"{sys.argv[1]}/scenarios/paper/{name}.toml", [
        "agents.start_time=0.0", "agents.control_period=0.002", f"duration={(ticks + 2) * 0.002:.3f}",
        "recorder.enabled=false"]))
    pbus = Keep()
    plant = a.plant_node(pbus, keys, expect=set())
    parts = {"open_tick": [], "account": []}
    """Thread CPU (ns) of the plant's parts called during the timed barrier."""

    def timed(name, fn):
        def call(*args):
            t0 = time.thread_time_ns()
            fn(*args)
            parts[name].append(time.thread_time_ns() - t0)
        return call

    untimed = plant.open_tick, plant.account
    plant.open_tick, plant.account = timed("open_tick", plant.open_tick), timed("account", plant.account)
    buses = [Keep() for _ in range(n)]
    nodes = [a.agent_node(buses[i], keys, i) for i in range(n)]
    me = n // 3
    on_cmd = pbus.handlers[keys.all_cmds]
    timed_parts = ("agent", "open_tick", "account", "barrier")
    got = {part: ([], []) for part in timed_parts}
    plant._maybe_begin()
    for k in range(ticks + 1):
        cold, counted = k % 2, k == ticks  # the last tick: its calls counted, not timed
        sent = {key: p for key, p in pbus.sent}
        pbus.sent.clear()
        cmds = []
        for i in range(n):
            key = keys.agent_tick(i)
            if i == me and counted:
                got["agent calls"] = calls(buses[i].handlers[key], key, sent[key])
            elif i == me:
                if cold:
                    sweep()
                t0 = time.thread_time_ns()
                buses[i].handlers[key](key, sent[key])
                got["agent"][cold].append(time.thread_time_ns() - t0)
            else:
                buses[i].handlers[key](key, sent[key])
            cmds.append(buses[i].sent.pop())
        for key, p in cmds[:-1]:
            on_cmd(key, p)
        if counted:
            plant.open_tick, plant.account = untimed  # the plant's own calls only
            got["barrier calls"] = calls(on_cmd, *cmds[-1])
            break
        for v in parts.values():
            v.clear()
        if cold:
            sweep()
        t0 = time.thread_time_ns()
        on_cmd(*cmds[-1])  # the barrier completes: hold, step, open the next tick, account
        got["barrier"][cold].append(time.thread_time_ns() - t0)
        for name, v in parts.items():
            if v:
                got[name][cold].append(v[0])
    out[n] = {part: [median(v[0]) / 1e3, median(v[1]) / 1e3] if part in timed_parts else list(v)
              for part, v in got.items()}
print(json.dumps(out))
'''


def _env(tree: Path) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(tree))


def publish(tree: Path) -> list[float]:
    """(plant s/tick, bytes published/tick, agent s/tick, messages an agent gets, their bytes)."""
    out = subprocess.run([sys.executable, "-c", _PUBLISH, str(tree)], cwd=tree, env=_env(tree), check=True,
                         capture_output=True, text=True, timeout=900).stdout.split()
    return [float(x) for x in out]


def cold(tree: Path, ticks: int) -> dict[str, dict[str, list[float]]]:
    """N → part ("agent", "open_tick", "account", "barrier") → [warm µs, cold µs], medians over ``ticks``;
    and "agent calls", "barrier calls" → [Python calls, C calls] of one tick."""
    out = subprocess.run([sys.executable, "-c", _COLD, str(tree), str(ticks)], cwd=tree, env=_env(tree), check=True,
                         capture_output=True, text=True, timeout=900).stdout
    return json.loads(out)


def run_cpu(tree: Path, grid: int, ticks: int, inproc: bool) -> float:
    """CPU s of every process of one ``diffmas run`` of ``ticks`` ticks of one plant step."""
    sets = [f"agents.grid={grid}", "agents.start_time=0.0", "agents.control_period=0.002",
            f"duration={ticks * 0.002:.3f}", "recorder.enabled=false"]
    with tempfile.TemporaryDirectory() as out:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-m", "diffmas", "run", str(tree / "scenarios/paper/grouping-4x4-mobile.toml"),
                        "--no-plots", "--quiet", "--out", out, *[x for s in sets for x in ("--set", s)],
                        *(["--inprocess"] if inproc else [])], cwd=tree, env=_env(tree), check=True, timeout=900)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def marginal(tree: Path, grid: int, inproc: bool) -> float:
    return (run_cpu(tree, grid, 300, inproc) - run_cpu(tree, grid, 100, inproc)) / 200


def recorder(tree: Path) -> tuple[int, float]:
    """(run.mcap bytes, the recorder process's CPU s) of a recorded grouping-9x9-mobile run."""
    import psutil

    with tempfile.TemporaryDirectory() as out:
        p = subprocess.Popen([sys.executable, "-m", "diffmas", "run",
                              str(tree / "scenarios/paper/grouping-9x9-mobile.toml"), "--no-plots", "--quiet",
                              "--out", out], cwd=tree, env=_env(tree))
        me, rec, cpu = psutil.Process(p.pid), None, 0.0
        while p.poll() is None:
            try:
                if rec is None:
                    for c in me.children(recursive=True):
                        try:
                            if any(f.path.endswith("run.mcap") for f in c.open_files()):
                                rec = psutil.Process(c.pid)
                        except psutil.Error:
                            continue
                else:
                    t = rec.cpu_times()
                    cpu = t.user + t.system
            except psutil.Error:
                pass
            time.sleep(0.05)
        if p.returncode != 0:
            raise SystemExit(f"diffmas run in {tree} failed ({p.returncode})")
        return os.path.getsize(Path(out) / "run.mcap"), cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--other", required=True, type=Path, help="a checkout of the commit to compare with")
    ap.add_argument("--parts", nargs="+", choices="abcd", default=list("abcd"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=100, help="part d: ticks per run (half warm, half cold)")
    a = ap.parse_args()
    trees = {"this": ROOT, "other": a.other.resolve()}
    tables = []
    if "a" in a.parts:
        got = {k: [publish(t) for _ in range(a.rounds)] for k, t in trees.items()}
        table = Table("Publish and handle one tick, N = 81 (CPU, best round)",
                      ["tree", "plant open_tick µs", "published KB/tick", "one agent's tick µs", "messages it gets",
                       "their KB"], note="one process; the agent's figure includes its controller.")
        for k, rows in got.items():
            best = [min(r[i] for r in rows) for i in range(5)]
            table.add(k, f"{best[0] * 1e6:.0f}", f"{best[1] / 1e3:.0f}", f"{best[2] * 1e6:.0f}", f"{best[3]:.0f}",
                      f"{best[4] / 1e3:.1f}")
        tables.append(table)
    if "b" in a.parts:
        table = Table("Marginal CPU per tick of a whole run (µs, median round)",
                      ["tree", "N", "over processes", "in-process", "lockstep protocol (difference)"],
                      note="every process of the run (RUSAGE_CHILDREN), (CPU of 300 ticks − CPU of 100) / 200.")
        for grid in (4, 9):
            got_b: dict[str, list[tuple[float, float]]] = {k: [] for k in trees}
            for _ in range(a.rounds):
                for k, t in trees.items():
                    got_b[k].append((marginal(t, grid, False), marginal(t, grid, True)))
            for k, pairs in got_b.items():
                procs, inproc = (statistics.median(r[i] for r in pairs) for i in (0, 1))
                table.add(k, grid * grid, f"{procs * 1e6:.0f}", f"{inproc * 1e6:.0f}", f"{(procs - inproc) * 1e6:.0f}")
        tables.append(table)
    if "c" in a.parts:
        got_c = {k: [recorder(t) for _ in range(a.rounds)] for k, t in trees.items()}
        table = Table("The recorder on grouping-9x9-mobile (median round)", ["tree", "run.mcap MB", "recorder CPU s"])
        for k, runs in got_c.items():
            table.add(k, f"{statistics.median(r[0] for r in runs) / 1e6:.2f}",
                      f"{statistics.median(r[1] for r in runs):.2f}")
        tables.append(table)
    if "d" in a.parts:
        got_d: dict[str, list[dict[str, dict[str, list[float]]]]] = {k: [] for k in trees}
        for _ in range(a.rounds):
            for k, t in trees.items():
                got_d[k].append(cold(t, a.ticks))
        table = Table("Warm and cold caches: thread CPU per call (µs, median of the rounds' medians)",
                      ["tree", "N", "agent warm", "agent cold", "open_tick warm", "open_tick cold",
                       "account warm", "account cold", "barrier warm", "barrier cold", "agent calls (Python, C)",
                       "barrier calls (Python, C)"],
                      note="one process, closed loop; cold: 64 MB swept through the caches before the call; "
                           "barrier: the plant's handling of a tick's last command (hold, step, open the next "
                           "tick, account the last), open_tick and account included; calls: those of one steady-state tick "
                           "(sys.setprofile; numpy operators and ufuncs not counted).")
        for k, rounds in got_d.items():
            for n in ("16", "81"):
                cells = [statistics.median(r[n][part][i] for r in rounds)
                         for part in ("agent", "open_tick", "account", "barrier") for i in (0, 1)]
                counts = [", ".join(str(c) for c in rounds[-1][n][part]) for part in ("agent calls", "barrier calls")]
                table.add(k, n, *(f"{c:.0f}" for c in cells), *counts)
        tables.append(table)
    emit(tables)
    print(json.dumps({"other": str(trees["other"])}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
