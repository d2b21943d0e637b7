#!/usr/bin/env python3
"""Per-tick cost of a run split over "hosts" (network namespaces joined by veth) beside loopback.

Both arms run the same node commands — ``diffmas router``, two ``diffmas agent`` groups
and ``diffmas plant`` — on the per-tick scenario of bench/bench_run.py (one plant step
per control tick, so a tick is the lockstep protocol: tick + state out, commands back):

  loopback  every node in this namespace, through a router on tcp/127.0.0.1;
  veth      router, plant and the two agent groups each in its own namespace, on a
            private bridged /24 (harness/netns.py), through the router's veth address;
  tls       as loopback, over tls/127.0.0.1 with the shipped docs/zenoh TLS examples
            and a CA made for the run (harness/tlscerts.py; needs openssl).

Arms alternate within one run, each going first in turn (so machine load hits both alike); the figure is the
plant's simulated-phase wall time (metrics.json ``wall_s.sim``) per tick, best and
median over --repeat runs, and each arm's ratio of medians to loopback's.  Needs root
for the namespaces (otherwise it says why and measures loopback only).

    python -m bench.bench_multihost [--ticks 300] [--repeat 3] [--grid 2 4] [--no-veth]   # root, for veth
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from bench.bench_run import PER_TICK_SCENARIO, per_tick_sets
from bench.report import Table, emit
from diffmas.bus.zconfig import free_port
from harness import (
    netns,
    tlscerts,
)
from harness.nodeprocs import NodeProcs, start_split_run

ROOT = Path(__file__).resolve().parent.parent

SCENARIO = str(PER_TICK_SCENARIO)
ROLES = ("router", "plant", "agents-0", "agents-1")
DEADLINE_S = 300.0


def one_run(grid: int, ticks: int, lan: netns.Lan | None, port: int,
            tls: tuple[Path, Path] | None = None) -> float:
    """Seconds per tick of one split run; in ``lan``'s namespaces, or on loopback when None;
    over TLS with ``tls`` = (router's, clients' --zenoh-config files)."""
    n = grid * grid
    groups = (range(0, n // 2), range(n // 2, n))
    proto = "tls" if tls else "tcp"
    with tempfile.TemporaryDirectory() as tmp:
        nodes = NodeProcs(Path(tmp) / "nodes.log")
        try:
            run = start_split_run(
                nodes, SCENARIO, per_tick_sets(grid, ticks),
                endpoint=lan.endpoint("router", port, proto) if lan else f"{proto}/127.0.0.1:{port}",
                run_id=f"bench{port}", out=Path(tmp) / "out", agent_groups=groups,
                where=lan.where if lan else (lambda role: None), deadline_s=DEADLINE_S,
                router_args=("--zenoh-config", str(tls[0])) if tls else (),
                client_args=("--zenoh-config", str(tls[1])) if tls else ())
            if run.statuses(timeout_s=DEADLINE_S) != [0, 0, 0]:
                raise SystemExit(f"a node failed:\n{nodes.log()}")
        finally:
            nodes.stop_all()
        wall = json.loads((Path(tmp) / "out" / "metrics.json").read_text())["wall_s"]
    return wall["sim"] / ticks


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--grid", type=int, nargs="+", default=[2, 4], help="n for n×n agents (one process each)")
    ap.add_argument("--no-veth", action="store_true",
                    help="skip the veth arm (no network namespaces, nothing listens off loopback)")
    a = ap.parse_args()
    print(f"# cpus={os.cpu_count()} python={sys.version.split()[0]} ticks={a.ticks} repeat={a.repeat}")
    reason = "--no-veth" if a.no_veth else netns.unavailable()
    if reason:
        print(f"# veth arm skipped: {reason}")
    no_tls = tlscerts.unavailable()
    if no_tls:
        print(f"# tls arm skipped: {no_tls}")
    arms = ["loopback", *([] if reason else ["veth"]), *([] if no_tls else ["tls"])]
    table = Table(f"Per-tick cost of the node commands across \"hosts\" ({a.ticks} one-step ticks; best and median "
                  f"of {a.repeat}, arms alternated)",
                  ["N agent processes", *(f"{arm} ms/tick (best / median)" for arm in arms),
                   *(f"{arm} / loopback" for arm in arms[1:])],
                  note="; ".join(f"{arm} arm skipped: {why}" for arm, why in (("veth", reason), ("tls", no_tls)) if why)
                  or "ratios of medians.")
    with tempfile.TemporaryDirectory() as pki_dir:
        tls = None if no_tls else tlscerts.zenoh_tls_configs(tlscerts.make_pki(Path(pki_dir)), Path(pki_dir))
        lan = None if reason else netns.Lan(ROLES)
        try:
            print(f"{'N':>4}" + "".join(f" {arm + ' us/tick best':>22} {'median':>7}" for arm in arms)
                  + "".join(f" {arm + '/loopback':>14}" for arm in arms[1:]))
            for grid in a.grid:
                times: dict[str, list[float]] = {arm: [] for arm in arms}
                for rep in range(a.repeat):
                    for arm in arms[rep % len(arms):] + arms[:rep % len(arms)]:  # each goes first in turn
                        # A fresh port per veth run: the namespace's stack may still hold the last one.
                        port = 7447 + len(times["veth"]) if arm == "veth" else free_port()
                        times[arm].append(one_run(grid, a.ticks, lan if arm == "veth" else None, port,
                                                  tls if arm == "tls" else None))
                med = {arm: statistics.median(t) for arm, t in times.items()}
                print(f"{grid * grid:>4}"
                      + "".join(f" {min(times[arm]) * 1e6:>22.0f} {med[arm] * 1e6:>7.0f}" for arm in arms)
                      + "".join(f" {med[arm] / med['loopback']:>14.2f}" for arm in arms[1:]), flush=True)
                table.add(grid * grid, *(f"{min(times[arm]) * 1e3:.2f} / {med[arm] * 1e3:.2f}" for arm in arms),
                          *(f"{med[arm] / med['loopback']:.2f}" for arm in arms[1:]))
        finally:
            if lan is not None:
                lan.close()
    emit([table])
    return 0

if __name__ == "__main__":
    sys.exit(main())
