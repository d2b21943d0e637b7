#!/usr/bin/env python3
"""What watching a run in Foxglove costs the run (prints its figures; not a test).

In one invocation, on this machine, rounds of the paper's 9×9 mobile run (81 agent
processes, the recorder on) over real processes, in turn:

  none    ``diffmas run`` without ``--foxglove``;
  idle    with ``--foxglove`` and no client connected;
  client  with ``--foxglove`` and a client (harness/fgclient.py, the Foxglove WebSocket
          protocol) subscribed to every channel and reading everything;

and prints, per variant, the best and median wall time of the simulation phase
(metrics.json ``wall_s.sim``: tick 0 to the last status) and of the whole command, the
ratio of ``client`` and ``idle`` to ``none`` (target ≤ 1.10), the view process's CPU
(user + system, all its threads: the Foxglove server's included) per tick (and, for
``client``, what it is more than ``idle``'s: the cost of serving), every other
role's CPU, and what the client received and its own CPU (this process's).  Every run
must give the same metrics.json apart from wall times.

    python -m bench.bench_foxglove [--rounds 3] [--scenario scenarios/paper/grouping-9x9-mobile.toml]
                                   [--variants none,idle,client]

With ``--parts RUN.mcap`` (a recording of that run) it prints instead the view node's
own CPU per tick by part, without processes: raw channels only, the views drawn every
tick, the views drawn every :data:`diffmas.view.node.FRAME_S`, and what one frame costs.

    python -m bench.bench_foxglove --parts out/grouping-9x9-mobile/run.mcap [--rounds 5] [--tick-wall 0.16]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from harness.fgclient import FoxgloveClient

ROOT = Path(__file__).resolve().parent.parent

_RUSAGE = re.compile(r"RUSAGE (\w+) \S+ user=([0-9.]+) sys=([0-9.]+)")
_URL = re.compile(r"Foxglove: open (ws://[0-9.]+:[0-9]+)")
_CLOSING = re.compile(r"diffmas view: served .*; (view frames dropped .*)$", re.M)


def one(scenario: str, variant: str, timeout: float = 900.0) -> dict[str, Any]:
    """One ``diffmas run``; its wall times, the view's CPU, what the client got."""
    with tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, PYTHONPATH=str(ROOT), DIFFMAS_RUSAGE="1")
        args = [sys.executable, "-m", "diffmas", "run", scenario, "--out", out, "--no-plots"]
        if variant != "none":
            args += ["--foxglove", "0"]
        t0 = time.perf_counter()
        own0 = resource.getrusage(resource.RUSAGE_SELF)
        proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        url: list[str] = []
        seen = threading.Event()

        def read() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                lines.append(line)
                m = _URL.search(line)
                if m and not url:
                    url.append(m.group(1))
                    seen.set()
            seen.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        client = None
        try:
            if variant == "client":
                assert seen.wait(120) and url, "".join(lines)
                client = FoxgloveClient(url[0])
            code = proc.wait(timeout=timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        wall = time.perf_counter() - t0
        reader.join(timeout=10)
        if client is not None:
            client.close()
        own1 = resource.getrusage(resource.RUSAGE_SELF)
        err = "".join(lines)
        if code != 0:
            raise SystemExit(f"{variant}: diffmas run failed ({code}):\n{err}")
        metrics = json.loads((Path(out) / "metrics.json").read_text())
    roles: dict[str, float] = {}
    for role, user, system in _RUSAGE.findall(err):
        roles[role] = roles.get(role, 0.0) + float(user) + float(system)
    cpu = roles.get("view")
    got = None
    if client is not None:
        with client.lock:
            msgs = client.got.messages
            got = {"messages": sum(len(v) for v in msgs.values()),
                   "cpu": own1.ru_utime + own1.ru_stime - own0.ru_utime - own0.ru_stime,
                   "bytes": sum(len(p) for v in msgs.values() for _, p in v),
                   "topics": len(msgs)}
    closing = _CLOSING.search(err)
    return {"wall": wall, "sim": metrics["wall_s"]["sim"], "cpu": cpu, "roles": roles, "got": got,
            "dropped": closing.group(1) if closing else None,
            "ticks": _ticks(metrics["resolved_scenario"]),
            "metrics": {k: v for k, v in metrics.items() if k != "wall_s"}}


def parts(mcap: str, repeats: int, tick_s: float) -> None:
    """The view node's own CPU per tick by part: a recording's bus messages fed as the
    node takes them (one tick per batch, ``tick_s`` wall s apart) into a sink that only
    counts (no SDK, no Zenoh); ``time.process_time``, best of ``repeats``."""
    from diffmas.recorder.foxglove import HELD
    from diffmas.recorder.reader import open_recording
    from diffmas.view.feed import ViewFeed
    from diffmas.view.node import FRAME_S

    rec = open_recording(mcap)
    batches: list[list[tuple[str, bytes]]] = []
    for ch, msg in rec.messages():
        if rec.is_bus(ch):
            if ch.topic == rec.keys.tick or not batches:
                batches.append([])
            batches[-1].append((ch.topic, msg.data))

    class Count:
        def __init__(self, views: bool) -> None:
            self.views = views

        def log(self, topic: str, payload: bytes, sim_ns: int) -> None:
            pass

        def tell_time(self, sim_ns: int) -> None:
            pass

        def watched(self) -> tuple[bool, bool]:
            return True, self.views

    def cost(views: bool, frame_s: float) -> tuple[float, int]:
        best = math.inf
        for _ in range(repeats):
            feed = ViewFeed(rec.keys, Count(views), rec.run_meta.get("scenario"), frame_s)
            t0 = time.process_time()
            for i, b in enumerate(batches):
                feed.feed([k for k, _ in b], [p for _, p in b], now=i * tick_s)
                feed.flush(i * tick_s)
            best = min(best, time.process_time() - t0)
        return 1e3 * best / len(batches), sum(feed.built[t] for t in HELD)

    raw, _ = cost(False, 0.0)
    every, n_every = cost(True, 0.0)
    paced, n_paced = cost(True, FRAME_S)
    draw = (every - paced) * len(batches) / max(n_every - n_paced, 1)
    print(f"{Path(mcap).name}: {len(batches)} ticks, {tick_s:g} wall s apart; view CPU per tick, best of {repeats}:\n"
          f"  raw channels only (stamp, count, hand over)       {raw:6.2f} ms\n"
          f"  with the views, field and scene drawn every tick {every:6.2f} ms ({n_every} frames)\n"
          f"  with the views, field and scene every {FRAME_S:g} s   {paced:6.2f} ms ({n_paced} frames)\n"
          f"  one field + scene frame drawn                     {2 * draw:6.2f} ms\n"
          f"  the views without drawing (decode, series, links) {paced - raw - n_paced * draw / len(batches):6.2f} ms")


def _ticks(scenario: dict[str, Any]) -> int:
    """Control ticks of a run: its duration over the control period."""
    return round(scenario["duration"] / scenario["agents"]["control_period"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper" / "grouping-9x9-mobile.toml"))
    ap.add_argument("--variants", default="none,idle,client", help="which of none,idle,client (none first)")
    ap.add_argument("--parts", metavar="RUN.mcap", help="only the view's CPU per tick by part, on this recording")
    ap.add_argument("--tick-wall", type=float, default=0.16, help="with --parts: wall s between ticks")
    a = ap.parse_args()
    if a.parts:
        parts(a.parts, max(a.rounds, 1), a.tick_wall)
        return
    variants = tuple(a.variants.split(","))
    if variants[0] != "none" or not set(variants) <= {"none", "idle", "client"}:
        raise SystemExit(f"--variants {a.variants}: none first, then idle and/or client")
    runs: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    for r in range(a.rounds):
        order = variants if r % 2 == 0 else tuple(reversed(variants))  # no variant always first
        for v in order:
            res = one(a.scenario, v)
            runs[v].append(res)
            print(f"round {r + 1} {v:6s}: sim {res['sim']:.2f} s, command {res['wall']:.2f} s"
                  + (f", view cpu {res['cpu']:.2f} s" if res["cpu"] is not None else "")
                  + ", cpu " + " ".join(f"{k} {v:.2f}" for k, v in sorted(res["roles"].items()) if k != "view")
                  + (f", client got {res['got']['messages']} msgs / {res['got']['bytes'] / 1e6:.1f} MB "
                     f"(its cpu {res['got']['cpu']:.2f} s)"
                     if res["got"] else "")
                  + (f"; {res['dropped']}" if res["got"] and res["dropped"] else ""), flush=True)
    same = all(x["metrics"] == runs["none"][0]["metrics"] for v in variants for x in runs[v])
    ticks = runs["none"][0]["ticks"]
    print(f"\n{Path(a.scenario).name}, {a.rounds} rounds; metrics.json identical apart from wall times: {same}")
    best = {v: min(x["sim"] for x in runs[v]) for v in variants}
    for v in variants:
        sims, walls = [x["sim"] for x in runs[v]], [x["wall"] for x in runs[v]]
        line = (f"  {v:6s} sim best {min(sims):.2f} s median {statistics.median(sims):.2f} s; "
                f"command best {min(walls):.2f} s median {statistics.median(walls):.2f} s")
        if v != "none":
            ratio = [x["sim"] / n["sim"] for x, n in zip(runs[v], runs["none"])]
            line += (f"; sim ÷ none: best {best[v] / best['none']:.3f}, per round "
                     + " ".join(f"{q:.3f}" for q in ratio))
            cpus = [x["cpu"] for x in runs[v] if x["cpu"] is not None]
            if cpus and ticks:
                line += f"; view cpu per tick {1e3 * statistics.median(cpus) / ticks:.1f} ms (median, {ticks} ticks)"
                idle = [x["cpu"] for x in runs.get("idle", []) if x["cpu"] is not None]
                if v == "client" and idle:  # what serving the client adds to a view that starts and listens
                    line += f", {1e3 * (statistics.median(cpus) - statistics.median(idle)) / ticks:.1f} ms more than idle"
        print(line)


if __name__ == "__main__":
    main()
