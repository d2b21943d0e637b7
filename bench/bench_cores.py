#!/usr/bin/env python3
"""CPU of the pure cores per control tick, at N = 16 and 81 (prints its figures; not a test).

The scenario is bench_run's per-tick one (one plant step per control tick, from t = 0).
It is run once in process over the in-memory bus, recording the inputs each pure core
got; then each core is replayed alone on those inputs, ``--repeat`` times, and the best
CPU time (``time.process_time``) is printed:

* agent side, per agent-tick: ``diffmas.agents.control.CvtController.decide`` (cell, certificate,
  centroid, command), and the :class:`diffmas.agents.neighbours.Knowledge` bookkeeping the node does
  around it (hear_many, expire, arrays, seqs);
* plant side, per plant tick: ``Radio.step``, the ground truth of the diagnostics
  (nearest_owner, then unpack_cells and cell_errors of the tick's cells), ``PlantCore.advance`` (field,
  sources, bodies), and the readings — with the plant process's heap setting
  (``diffmas.runs.heap``);
* ``nearest_owner`` on a thread in a fresh process with glibc's own heap thresholds and with
  the plant's (``bench/heap_probe.py``: page faults and CPU per call);
* one RK4 step of the field with each of its two Laplacians.

Replays are checked against the recorded outputs, so the figure is of the same work.

    python -m bench.bench_cores [--grids 4,9] [--ticks 300] [--repeat 5]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from unittest.mock import patch

import numpy as np

from bench.bench_obstacles import _cpu  # (least CPU seconds of `repeat` runs)
from bench.report import Table, emit
from diffmas.runs.heap import keep_freed_memory

ROOT = Path(__file__).resolve().parent.parent


@dataclass
class Recorded:
    """What the pure cores were called with during one in-process run."""

    decide: list[tuple[Any, Any, Any]] = field(default_factory=list)
    """(controller, Observation, Action) per agent-tick of the built-in law."""
    knowledge: dict[int, list[list[Any]]] = field(default_factory=dict)
    """agent → per tick (hear_many args, now, expiry)."""
    truth: list[list[Any]] = field(default_factory=list)
    """per tick: [nearest_owner args, unpack_cells args, the agents given to cell_errors]."""
    radio: list[tuple] = field(default_factory=list)
    """per tick: Radio.step args."""
    advance: list[tuple[np.ndarray, np.ndarray, int]] = field(default_factory=list)
    """per advance: (held accelerations (N, 2), sprays (N,), steps)."""
    cell_area: float = 0.0
    positions: np.ndarray | None = None
    """(N, 2) initial robot positions."""
    plant: Any = None
    """The plant node (its parameters, initial positions and radio configuration)."""


def record(grid: int, ticks: int) -> Recorded:
    """Run the per-tick scenario in process, recording the cores' inputs.

    The recording wraps the functions the nodes call (the built-in law's method, module
    attributes of the plant's ledger, and methods of the plant node's own core and radio)
    for this process only.
    """
    import diffmas.plant.ledger as plant_ledger
    from bench.bench_run import PER_TICK_SCENARIO, per_tick_sets
    from diffmas.agents.control import CvtController
    from diffmas.agents.controller import Action, Observation
    from diffmas.plant.truth import cell_errors, unpack_cells
    from diffmas.runs.assembly import assemble
    from diffmas.runs.inprocess import run_inprocess
    from diffmas.scenario.root import load_scenario
    from diffmas.world.voronoi import nearest_owner

    rec = Recorded()
    law = CvtController.decide

    def law_rec(self: CvtController, obs: Observation) -> Action:
        out = law(self, obs)
        rec.decide.append((self, obs, out))
        return out

    def nearest_owner_rec(*args: Any) -> Any:
        rec.truth.append([args, None, None])
        return nearest_owner(*args)

    def unpack_cells_rec(cells: Any, m: int) -> Any:
        rec.truth[-1][1] = (list(cells), m)
        return unpack_cells(cells, m)

    def cell_errors_rec(believed: Any, owner: Any, agents: Any, area: float) -> Any:
        rec.truth[-1][2] = np.array(agents, copy=True)
        return cell_errors(believed, owner, agents, area)

    def install(plant: Any) -> None:
        rec.plant = plant
        rec.cell_area = plant.ledger.cell_area
        step, advance = plant.radio.step, plant.core.advance

        def step_rec(*args: Any) -> Any:
            rec.radio.append(tuple(np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args))
            return step(*args)

        def advance_rec(steps: int, chunk: Any = None) -> Any:
            b = plant.core.bodies
            rec.advance.append((b.a.copy(), b.spray.copy(), steps))
            return advance(steps, chunk)

        plant.radio.step, plant.core.advance = step_rec, advance_rec

    # The names as the callers look them up: the built-in controller's decide each tick, and
    # the ledger's imports of the ground-truth functions.
    with (patch.object(CvtController, "decide", law_rec),
          patch.object(plant_ledger, "nearest_owner", nearest_owner_rec),
          patch.object(plant_ledger, "unpack_cells", unpack_cells_rec),
          patch.object(plant_ledger, "cell_errors", cell_errors_rec)):
        s = load_scenario(PER_TICK_SCENARIO, per_tick_sets(grid, ticks)[1::2])
        a = assemble(s)
        rec.positions = a.positions
        rec.knowledge = _record_knowledge(a, lambda: run_inprocess(a, install_plant=install))
    return rec


def _record_knowledge(a: Any, run: Callable[[], Any]) -> dict[int, list[list[Any]]]:
    """Run, recording each agent's Knowledge.hear_many / expire calls."""
    from diffmas.agents.neighbours import Knowledge

    calls: dict[int, list[list[Any]]] = {}
    hear_many, expire = Knowledge.hear_many, Knowledge.expire
    owner: dict[int, int] = {}

    def hear_rec(self: Knowledge, *args: Any) -> Any:
        key = owner.setdefault(id(self), len(owner))
        calls.setdefault(key, []).append([args, None])
        return hear_many(self, *args)

    def expire_rec(self: Knowledge, now: float, expiry: float | None) -> Any:
        calls[owner[id(self)]][-1][1] = (now, expiry)
        return expire(self, now, expiry)

    with patch.object(Knowledge, "hear_many", hear_rec), patch.object(Knowledge, "expire", expire_rec):
        run()
    return calls


def same_decision(a: Any, b: Any) -> bool:
    """Bit for bit: every field equal, the cell masks (and an avoidance acceleration) identical."""
    return all((np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y)
               for x, y in ((getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__))


def bench_agents(rec: Recorded, repeat: int) -> dict[str, float]:
    """µs per agent-tick of the built-in law (each robot's own controller, on its observations)
    and of the Knowledge bookkeeping."""
    from diffmas.agents.neighbours import Knowledge

    for ctl, obs, action in rec.decide:
        if not same_decision(ctl.decide(obs), action):
            raise SystemExit("decide replay differs from the run")

    def run_decide() -> None:
        for ctl, obs, _ in rec.decide:
            ctl.decide(obs)

    def run_knowledge() -> None:
        for calls in rec.knowledge.values():
            k = Knowledge()
            for args, (now, expiry) in calls:
                k.hear_many(*args)
                k.expire(now, expiry)
                k.arrays()
                k.seqs()

    n_decide = len(rec.decide)
    n_know = sum(len(c) for c in rec.knowledge.values())
    return {"decide": _cpu(run_decide, repeat) / n_decide * 1e6,
            "knowledge": _cpu(run_knowledge, repeat) / n_know * 1e6}


def bench_plant(rec: Recorded, repeat: int) -> dict[str, float]:
    """µs per plant tick of the radio, the ground truth, the plant core and the readings."""
    from diffmas.plant.radio import Radio
    from diffmas.plant.truth import cell_errors, unpack_cells
    from diffmas.plant.world import PlantCore
    from diffmas.world.voronoi import nearest_owner

    plant = rec.plant
    ticks = len(rec.radio)
    positions = rec.positions
    if positions is None:
        raise SystemExit("the recording holds no initial positions")

    def run_radio() -> None:
        radio = Radio(plant.radio.cfg, plant.radio.n, plant.radio.period)
        for args in rec.radio:
            radio.step(*args)

    def run_truth() -> None:
        for args, unpack, agents in rec.truth:
            owner = nearest_owner(*args)
            if unpack is not None and agents is not None:
                cells, _ = unpack_cells(*unpack)
                cell_errors(cells, owner, agents, rec.cell_area)

    def run_core() -> PlantCore:
        core = PlantCore(plant.core.params, positions)
        for a, spray, steps in rec.advance:
            core.bodies.a[:], core.bodies.spray[:] = a, spray
            core.advance(steps)
        return core

    def run_readings() -> None:
        for _ in range(ticks):
            plant.core.readings()

    core = run_core()
    if not (np.array_equal(core.field.rho, plant.core.field.rho) and np.array_equal(core.bodies.p, plant.core.bodies.p)):
        raise SystemExit("plant core replay differs from the run")
    return {"radio.step": _cpu(run_radio, repeat) / ticks * 1e6,
            "truth": _cpu(run_truth, repeat) / len(rec.truth) * 1e6,
            "advance": _cpu(run_core, repeat) / ticks * 1e6,
            "readings": _cpu(run_readings, repeat) / ticks * 1e6}


def bench_field(repeat: int, steps: int = 2000) -> dict[str, float]:
    """µs per RK4 step of the paper's field (29 × 29, Neumann, one source) with each
    Laplacian: the two matrix products the field uses up to ``MATMUL_MAX_M`` nodes a side,
    and the slices it uses beyond (the same results to rounding, checked here)."""
    from diffmas.plant.field import DiffusionField
    from diffmas.plant.grid import Grid

    grid = Grid(30)
    src = grid.nearest(0.75, 0.35)

    def forcing(t: float) -> np.ndarray:
        f = np.zeros(grid.size)
        f[src] = 20.0 * np.exp(-t)
        return f

    def field(matmul: bool) -> DiffusionField:
        f = DiffusionField(grid, 0.01, "neumann", "rk4")
        if not matmul:
            f._op = None  # the slice Laplacian of larger grids
        return f

    def run(matmul: bool) -> Callable[[], DiffusionField]:
        def go() -> DiffusionField:
            f = field(matmul)
            for n in range(steps):
                f.step(n * 0.002, 0.002, forcing)
            return f
        return go

    a, b = run(True)(), run(False)()
    if not np.allclose(a.rho, b.rho, rtol=1e-12, atol=1e-12 * np.abs(b.rho).max()):
        raise SystemExit("the two Laplacians give different fields")
    return {"matmul": _cpu(run(True), repeat) / steps * 1e6, "slices": _cpu(run(False), repeat) / steps * 1e6}


def heap_probe(mode: str, n: int) -> dict[str, float]:
    """bench/heap_probe.py in a fresh process (see there)."""
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "heap_probe.py"), mode, str(n)], capture_output=True,
                         text=True, timeout=300, check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return json.loads(out.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grids", default="4,9", help="robot grids (N = grid²), comma-separated")
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    keep_freed_memory()  # as the plant process does (diffmas.heap)
    print(f"# cpus={os.cpu_count()} python={sys.version.split()[0]} numpy={np.__version__}")
    print(f"# CPU µs (best of {a.repeat} replays of one recorded in-process run, {a.ticks} ticks)")
    print(f"{'N':>4} {'decide/agent-tick':>18} {'knowledge/agent-tick':>21} {'radio/tick':>11} "
          f"{'truth/tick':>11} {'advance/tick':>13} {'readings/tick':>14}")
    cores = Table(f"CPU of the pure cores (µs; best of {a.repeat} replays of one recorded in-process run, "
                  f"{a.ticks} ticks)",
                  ["N", "decide / agent-tick", "knowledge / agent-tick", "radio / tick", "truth / tick",
                   "advance / tick", "readings / tick"],
                  note="decide: agents.control.CvtController.decide; knowledge: the node's Knowledge bookkeeping; radio: "
                       "Radio.step; truth: the diagnostics' ground truth; advance: PlantCore.advance (one step).")
    for grid in (int(g) for g in a.grids.split(",")):
        rec = record(grid, a.ticks)
        # The recording holds millions of objects: keep the collector from rescanning them
        # during the replays (it would be timed as the cores' cost).
        gc.collect()
        gc.freeze()
        ag, pl = bench_agents(rec, a.repeat), bench_plant(rec, a.repeat)
        print(f"{grid * grid:>4} {ag['decide']:>18.1f} {ag['knowledge']:>21.1f} {pl['radio.step']:>11.1f} "
              f"{pl['truth']:>11.1f} {pl['advance']:>13.1f} {pl['readings']:>14.1f}", flush=True)
        cores.add(grid * grid, *(f"{x:.1f}" for x in (ag["decide"], ag["knowledge"], pl["radio.step"], pl["truth"],
                                                      pl["advance"], pl["readings"])))
        del rec
        gc.unfreeze()
    heap = Table("nearest_owner on a thread in a fresh process, per call, under each heap setting (diffmas/runs/heap.py)",
                 ["N", "glibc's thresholds µs", "page faults", "kept heap µs", "page faults (kept)"])
    for grid in (int(g) for g in a.grids.split(",")):
        n = grid * grid
        d, k = heap_probe("default", n), heap_probe("keep", n)
        heap.add(n, f"{d['us']:.0f}", f"{d['faults']:.0f}", f"{k['us']:.0f}", f"{k['faults']:.0f}")
        print(f"# nearest_owner at N = {n} on a thread, fresh process: glibc's thresholds {d['us']:.0f} µs and "
              f"{d['faults']:.0f} page faults a call; the plant's kept heap {k['us']:.0f} µs, {k['faults']:.0f} faults")
    fl = bench_field(a.repeat)
    print(f"# field RK4 step, 29 x 29: {fl['matmul']:.1f} µs with the matrix-product Laplacian (used), "
          f"{fl['slices']:.1f} µs with slices ({fl['slices'] / fl['matmul']:.2f}x)")
    field = Table("One RK4 step of the field, 29 × 29 interior nodes (µs)",
                  ["matrix-product Laplacian (used)", "slice stencil", "slices / products"])
    field.add(f"{fl['matmul']:.1f}", f"{fl['slices']:.1f}", f"{fl['slices'] / fl['matmul']:.2f}")
    emit([cores, heap, field])
    return 0


if __name__ == "__main__":
    sys.exit(main())
