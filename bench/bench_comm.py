#!/usr/bin/env python3
"""Communication cost per agent per tick against N, broadcast vs range-limited (not a test).

(a) In-process (the same nodes over the in-memory bus), N = 4 … 400: what each agent
    receives per tick — messages, bytes, beacons heard — and sends, counted at its bus;
    the plant's bytes out per tick; and the loop's wall time per tick.
(b) Real processes (``diffmas run``, one process per agent), N = 4 … 81: messages and
    bytes per agent per tick as the recorder saw them on the bus (run.mcap); and the wall
    time and agents' CPU per tick of the protocol (``DIFFMAS_RUSAGE``, 1-step ticks, the
    difference of a long and a short run so that start-up cancels).

Broadcast: every robot hears every beacon.  Range-limited: a beacon reaches robots within
``range`` = K grid spacings (K = 4.5 by default, 0.45 at 9×9), so a robot's neighbourhood
stays the same size as the swarm grows; the search starts at one spacing and grows by half
a spacing.  Messages per agent per tick stay 1 in (its AgentTick, which carries the
beacons heard) and 1 out in both modes; the bytes follow the beacons heard.  Keyed:
range-limited with the beacons robot to robot over Zenoh on spatial keys
(``comm.beacons = "keyed"``): each robot also receives the beacons of the cells it
subscribes to and sends its own — messages in grow with the neighbourhood, not with N.

    python -m bench.bench_comm [--grids 2,4,6,9,12,15,20] [--process-grids 2,4,6,9] [--spacings 4.5]
                               [--ticks 50,250] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.report import Table, emit

ROOT = Path(__file__).resolve().parent.parent

BASE = ROOT / "scenarios" / "paper" / "grouping-4x4-mobile.toml"


def sets_for(grid: int, mode: str, spacings: float, duration: float) -> list[str]:
    spacing = 1.0 / (grid + 1)
    out = [f"agents.grid={grid}", f"agents.spray_gain={324.0 / grid ** 2!r}", f"duration={duration!r}"]
    if mode in ("range", "keyed"):
        out += ["comm.mode=range", f"comm.range={spacings * spacing!r}", f"comm.search_start={spacing!r}",
                f"comm.search_step={spacing / 2!r}"]
    if mode == "keyed":
        out += ["comm.beacons='keyed'"]
    return out


class Counting:
    """An agent's bus that counts what reaches it and what it sends."""

    def __init__(self, bus) -> None:
        self.bus = bus
        self.msgs_in = self.bytes_in = self.msgs_out = self.bytes_out = 0
        self._wrapped: list = []  # (key expression, handler, what subscribed it)

    def publish(self, key, payload, t=None):
        self.msgs_out += 1
        self.bytes_out += len(payload)
        self.bus.publish(key, payload, t)

    def subscribe(self, keyexpr, handler):
        def counted(k, p):
            self.msgs_in += 1
            self.bytes_in += len(p)
            handler(k, p)

        self._wrapped.append((keyexpr, handler, counted))
        self.bus.subscribe(keyexpr, counted)

    def unsubscribe(self, keyexpr, handler):
        for sub in [s for s in self._wrapped if s[0] == keyexpr and s[1] == handler]:
            self._wrapped.remove(sub)
            self.bus.unsubscribe(keyexpr, sub[2])

    def watch_tokens(self, keyexpr, handler):
        self.bus.watch_tokens(keyexpr, handler)

    def declare_token(self, key):
        self.bus.declare_token(key)

    def dispatch(self, timeout=None):
        return self.bus.dispatch(timeout)


def inprocess(grid: int, mode: str, spacings: float, duration: float) -> dict:
    from diffmas.bus import codec
    from diffmas.bus.keys import Keys
    from diffmas.bus.messages import Start
    from diffmas.bus.transport import MemoryBus, MemoryHub
    from diffmas.runs.assembly import assemble
    from diffmas.runs.collector import Collector
    from diffmas.runs.inprocess import admit
    from diffmas.scenario.root import load_scenario

    s = load_scenario(BASE, sets_for(grid, mode, spacings, duration) + ["comm.diagnostics=false"])
    a = assemble(s)
    keys = Keys("bench")
    hub = MemoryHub()
    collector = Collector(MemoryBus(hub), keys)
    plant_bus = Counting(MemoryBus(hub))
    _plant = a.plant_node(plant_bus, keys)  # held: the node serves the run through its subscriptions
    buses = [Counting(MemoryBus(hub)) for _ in range(a.n_agents)]
    nodes = [a.agent_node(buses[i], keys, i) for i in range(a.n_agents)]
    launcher = MemoryBus(hub)
    admit(nodes, hub, launcher, keys)
    t0 = time.perf_counter()
    launcher.publish(keys.start, codec.encode(Start(expect=tuple(f"agent/{i}" for i in range(a.n_agents)),
                                                    wall_time=0.0)))
    hub.run()
    wall = time.perf_counter() - t0
    assert collector.result.complete and nodes
    done = collector.result.done
    if done is None or done.comm is None:
        raise SystemExit(f"N = {a.n_agents} {mode}: the run ended without a Done carrying its comm totals")
    ticks = done.ticks
    n = a.n_agents
    per = lambda attr: sum(getattr(b, attr) for b in buses) / (n * ticks)  # noqa: E731
    c = done.comm
    return {"N": n, "mode": mode, "ticks": ticks, "msgs_in": per("msgs_in"), "bytes_in": per("bytes_in"),
            "msgs_out": per("msgs_out"), "bytes_out": per("bytes_out"), "beacons": c.delivered / (n * ticks),
            "plant_bytes_out": plant_bus.bytes_out / ticks, "wall_ms_per_tick": 1e3 * wall / ticks,
            "certified": c.certified / max(1, c.agent_ticks), "P_final": collector.result.P[-1]}


_RUSAGE = re.compile(r"RUSAGE agent (\d+) user=([\d.]+) sys=([\d.]+)")


def _cli(sets: list[str], out: str, rusage: bool = False) -> tuple[dict, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if rusage:
        env["DIFFMAS_RUSAGE"] = "1"
    proc = subprocess.run([sys.executable, "-m", "diffmas", "run", str(BASE), "--out", out, "--quiet",
                           "--no-plots", *[x for s in sets for x in ("--set", s)]],
                          env=env, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise SystemExit(f"diffmas run failed:\n{proc.stderr}")
    return json.loads((Path(out) / "metrics.json").read_text()), proc.stderr


def processes(grid: int, mode: str, spacings: float, duration: float, ticks: tuple[int, int]) -> dict:
    """Messages and bytes per agent per tick as recorded (run.mcap) from a real run; then the
    wall time and agent CPU per tick from two runs of one-plant-step ticks (the difference
    of a long and a short run, so start-up cancels)."""
    from mcap.reader import make_reader

    from diffmas.bus import topics
    from diffmas.bus.catalog import topic_for_key
    from diffmas.bus.keys import Keys

    with tempfile.TemporaryDirectory() as out:
        m, _ = _cli(sets_for(grid, mode, spacings, duration), out)
        n = m["n_agents"]
        with open(Path(out) / "run.mcap", "rb") as fh:
            reader = make_reader(fh)
            count: dict[object, list[int]] = {}  # a row of the topic table (None: not the run's) → [messages, bytes]
            keys = None
            for _, ch, msg in reader.iter_messages():
                if not ch.topic.startswith("diffmas/"):
                    continue  # the recorder's own Foxglove views
                keys = keys or Keys(ch.topic.split("/")[1])
                kind = topic_for_key(keys, ch.topic)
                c = count.setdefault((kind, ch.topic) if kind in (topics.AGENT_TICK, topics.CMD, topics.BEACON) else kind,
                                     [0, 0])
                c[0] += 1
                c[1] += len(msg.data)
    ticks_run = count[topics.TICK][0]
    per_key = [(k[0], v) for k, v in count.items() if isinstance(k, tuple)]
    states = [v for kind, v in per_key if kind is topics.AGENT_TICK]  # each agent's AgentTick
    cmds = [v for kind, v in per_key if kind is topics.CMD]
    sent = [v for kind, v in per_key if kind is topics.BEACON]  # keyed: once each, as published
    sent_n, sent_b = sum(v[0] for v in sent), sum(v[1] for v in sent)
    # Keyed: each robot also receives the beacons of its cells (counted by the robots).
    got = m["comm"]["keyed"]["received_total"] if mode == "keyed" else 0
    got_b = got * sent_b / sent_n if sent_n else 0.0
    row = {"N": n, "mode": mode, "processes": m["agent_processes"],
           "msgs_in": (sum(v[0] for v in states) + got) / n / ticks_run,
           "bytes_in": (sum(v[1] for v in states) + got_b) / n / ticks_run,
           "msgs_out": (sum(v[0] for v in cmds) + sent_n) / (n * ticks_run),
           "bytes_out": (sum(v[1] for v in cmds) + sent_b) / (n * ticks_run),
           "beacons": m["comm"]["delivered"] / (n * ticks_run)}
    cost = []
    for k in ticks:
        sets = sets_for(grid, mode, spacings, round(k * 0.002, 6)) + [
            "agents.start_time=0.0", "agents.control_period=0.002", "recorder.enabled=false",
            "comm.diagnostics=false"]
        with tempfile.TemporaryDirectory() as out:
            mk, err = _cli(sets, out, rusage=True)
        cpu = [float(u) + float(s) for _, u, s in _RUSAGE.findall(err)]
        cost.append((mk["wall_s"]["sim"], sum(cpu) / max(1, len(cpu))))
    dk = ticks[1] - ticks[0]
    row["sim_ms_per_tick"] = 1e3 * (cost[1][0] - cost[0][0]) / dk
    row["agent_cpu_ms_per_tick"] = 1e3 * (cost[1][1] - cost[0][1]) / dk
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grids", default="2,4,6,9,12,15,20", help="in-process n (N = n²)")
    ap.add_argument("--process-grids", default="2,4,6,9", help="real-process n (N = n²); empty to skip")
    ap.add_argument("--spacings", type=float, default=4.5, help="range-limited: range in grid spacings")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated s per run (ticks at 0.4, 0.6, ...)")
    ap.add_argument("--ticks", default="50,250", help="real processes: the short and long runs of 1-step ticks")
    ap.add_argument("--json", action="store_true", help="also print the rows as JSON")
    a = ap.parse_args()
    rows = []
    inproc = Table(f"In-process, per agent per tick (range = {a.spacings} grid spacings)",
                   ["N", "mode", "msgs in", "bytes in", "beacons heard", "msgs out", "bytes out", "plant kB out",
                    "ms/tick", "certified"],
                   note="The same nodes over the in-memory bus, counted at each agent's bus; ms/tick: the "
                        "whole loop's wall time per control tick.")
    print(f"# (a) in-process: per agent per tick (range = {a.spacings} spacings)")
    print(f"{'N':>4} {'mode':<9} {'msgs in':>7} {'bytes in':>9} {'beacons':>8} {'msgs out':>8} {'bytes out':>9} "
          f"{'plant kB out':>12} {'ms/tick':>8} {'certified':>9}")
    for g in [int(x) for x in a.grids.split(",") if x]:
        for mode in ("broadcast", "range", "keyed"):
            r = inprocess(g, mode, a.spacings, a.duration)
            rows.append(r)
            print(f"{r['N']:>4} {mode:<9} {r['msgs_in']:>7.2f} {r['bytes_in']:>9.0f} {r['beacons']:>8.1f} "
                  f"{r['msgs_out']:>8.2f} {r['bytes_out']:>9.0f} {r['plant_bytes_out'] / 1e3:>12.1f} "
                  f"{r['wall_ms_per_tick']:>8.1f} {r['certified']:>9.2f}", flush=True)
            inproc.add(r["N"], mode, f"{r['msgs_in']:.2f}", f"{r['bytes_in']:.0f}", f"{r['beacons']:.1f}",
                       f"{r['msgs_out']:.2f}", f"{r['bytes_out']:.0f}", f"{r['plant_bytes_out'] / 1e3:.1f}",
                       f"{r['wall_ms_per_tick']:.1f}", f"{r['certified']:.2f}")
    tables = [inproc]
    grids = [int(x) for x in a.process_grids.split(",") if x]
    if grids:
        t1, t2 = (int(x) for x in a.ticks.split(","))
        procs = Table("Real processes, one per agent, per agent per tick",
                      ["N", "mode", "processes", "msgs in", "bytes in", "beacons heard", "msgs out", "bytes out",
                       "sim ms/tick", "agent CPU ms/tick"],
                      note=f"Messages and bytes as recorded in run.mcap; sim and agent CPU per tick of the protocol "
                           f"(one plant step per tick, recorder off, {t2} minus {t1} ticks so start-up cancels).")
        tables.append(procs)
        print("# (b) real processes, one per agent: per agent per tick as recorded in run.mcap; then the")
        print(f"#     protocol's cost per tick (1-plant-step ticks, recorder off, {t2} minus {t1} ticks)")
        print(f"{'N':>4} {'mode':<9} {'procs':>5} {'msgs in':>7} {'bytes in':>9} {'beacons':>8} {'msgs out':>8} "
              f"{'bytes out':>9} {'sim ms/tick':>11} {'agent CPU ms/tick':>17}")
        for g in grids:
            for mode in ("broadcast", "range", "keyed"):
                r = processes(g, mode, a.spacings, a.duration, (t1, t2))
                rows.append(r)
                print(f"{r['N']:>4} {mode:<9} {r['processes']:>5} {r['msgs_in']:>7.2f} {r['bytes_in']:>9.0f} "
                      f"{r['beacons']:>8.1f} {r['msgs_out']:>8.2f} {r['bytes_out']:>9.0f} "
                      f"{r['sim_ms_per_tick']:>11.2f} {r['agent_cpu_ms_per_tick']:>17.3f}", flush=True)
                procs.add(r["N"], mode, r["processes"], f"{r['msgs_in']:.2f}", f"{r['bytes_in']:.0f}",
                          f"{r['beacons']:.1f}", f"{r['msgs_out']:.2f}", f"{r['bytes_out']:.0f}",
                          f"{r['sim_ms_per_tick']:.2f}", f"{r['agent_cpu_ms_per_tick']:.3f}")
    if a.json:
        print(json.dumps(rows, indent=1))
    emit(tables)
    return 0


if __name__ == "__main__":
    sys.exit(main())
