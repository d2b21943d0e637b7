"""A sweep from planned runs to its tables: resume, run (here or on a cluster), commit, tabulate.

:func:`run_study` is the body of ``diffmas sweep`` once the input is valid: it skips the
runs ``--resume`` finds finished (:mod:`diffmas.sweep.resume`), has the others run by
:func:`diffmas.sweep.local.run_local` or, with ``--cluster``,
:func:`diffmas.sweep.cluster.run_cluster`, commits each run's outputs to
``DIR/runs/<name>/`` as it finishes, and writes the tidy ``runs.csv`` / ``runs.parquet``
(:mod:`diffmas.sweep.runs_table`), then ``table.json``, ``table.md`` and the comparison plots,
all from the same per-run records and metrics. A run that failed on every try leaves
its logs in ``DIR/runs/<name>/``, is named on stderr, and the sweep exits 1 after the
others have finished (with ``runs.csv`` written and no ``table.json``).
"""

from __future__ import annotations

import dataclasses
import json
import secrets
import sys
import time
from collections.abc import Callable
from typing import Any

import msgspec

from diffmas.bus.keys import check_run_id
from diffmas.report.output import write_json
from diffmas.sweep.plan import PlannedRun, SweepPlan, build_table, table_markdown
from diffmas.sweep.progress import Progress
from diffmas.sweep.resume import (
    RunRecord,
    clear_partials,
    commit,
    final_dir,
    finished,
    partial_dir,
    run_hash,
    scenario_hash,
)
from diffmas.sweep.runs_table import tidy_rows, write_runs_table


def run_study(req: Any, *, cluster: str | None, resume: bool, say: Callable[[str], None]) -> int:
    """Run the sweep ``req`` (a validated :class:`diffmas.cli.sweep.SweepRequest`); the exit status."""
    sw, out = req.plan.sweep, req.out
    sweep_id = secrets.token_hex(4)
    clear_partials(out)
    hashes = {r.name: run_hash(r.scenario) for r, _ in req.runs}
    records: dict[str, RunRecord] = {}
    if resume:
        for r, _ in req.runs:
            rec = finished(out, r.name, hashes[r.name])
            if rec is not None:
                records[r.name] = rec
    skipped = len(records)
    # Per-sweep run ids: two sweeps (on one cluster, or one machine) never share a key prefix.
    todo = [(r, dataclasses.replace(rreq, out=partial_dir(out, r.name), run_id=_run_id(sweep_id, r.name)))
            for r, rreq in req.runs if r.name not in records]
    where = f"on the Dask cluster at {cluster}" if cluster else (
        f"{req.jobs} at a time, " + ("in-process" if req.inprocess else "over processes"))
    say(f"diffmas sweep {sw.name}: {len(req.runs)} runs, {where} -> {out}"
        + (f"; {skipped} already finished (--resume), {len(todo)} to run" if resume else ""))
    progress = Progress(len(req.runs), say, skipped=skipped)
    metrics: dict[str, dict[str, Any]] = {}
    logs: dict[str, str] = {}

    def finish(run: PlannedRun, *, ok: bool, attempts: int, wall_s: float, host: str, worker: str,
               why: str = "", log: str = "") -> None:
        d = partial_dir(out, run.name)
        m: dict[str, Any] = {}
        if ok:
            try:
                m = json.loads((d / "metrics.json").read_text())
                if scenario_hash(m["resolved_scenario"], m.get("seed")) != hashes[run.name]:
                    ok, why = False, (f"ran another scenario than planned on {host} (another diffmas version "
                                      f"there?); its resolved_scenario is in {final_dir(out, run.name)}/metrics.json")
            except (OSError, ValueError, KeyError) as exc:
                ok, why = False, f"finished but its metrics.json cannot be read: {exc}"
        rec = RunRecord(run.name, run.label, hashes[run.name], "done" if ok else "failed", attempts, wall_s,
                        host, worker, sweep_id, error=why)
        dst = commit(out, rec)
        records[run.name] = rec
        if ok:
            metrics[run.name] = m
            seed = "" if run.seed is None else f" seed {run.seed}"
            on = "" if worker == "local" else f" on {host} ({worker})"
            progress.finished(run.name, f"{run.label}{seed}: {run.scenario.n_agents} agents, {wall_s:.1f} s{on}")
        else:
            logs[run.name] = f"run {run.label!r} ({run.name}) {why}; its log, {dst / 'log.txt'}:\n{log or '(no log)'}"
            progress.fail(run.name, f"run {run.label!r} {why}")

    t0 = time.monotonic()
    workers: list[str] = []
    if cluster:
        from diffmas.sweep.cluster import run_cluster

        workers = run_cluster(cluster, todo, sweep=sw, sweep_id=sweep_id, plots=req.plots, progress=progress,
                              finish=finish)
    else:
        from diffmas.sweep.local import run_local

        run_local(todo, sweep=sw, jobs=req.jobs, inprocess=req.inprocess, plots=req.plots, progress=progress,
                  finish=finish)
    total = time.monotonic() - t0
    clear_partials(out)  # every run is committed (finished or failed): nothing is in progress
    for r, _ in req.runs:  # the runs --resume skipped
        if r.name not in metrics and records.get(r.name) and records[r.name].status == "done":
            metrics[r.name] = json.loads((final_dir(out, r.name) / "metrics.json").read_text())
    tables = write_runs_table(tidy_rows(req.plan, records, metrics), out)
    for line in progress.summary():
        say(f"{sw.name}: {line.strip()}")
    if progress.failed:
        for text in logs.values():
            print(f"diffmas sweep: {text}", file=sys.stderr)
        print(f"diffmas sweep: {len(progress.failed)} of {len(req.runs)} runs failed "
              f"({', '.join(progress.failed)}); the others are in {out / 'runs'} and {tables[0]}", file=sys.stderr)
        return 1
    ran = [records[r.name] for r, _ in todo]
    wall = {"total_s": total, "runs": len(req.runs), "jobs": req.jobs,
            "runner": "cluster" if cluster else ("inprocess" if req.inprocess else "processes"),
            "per_run_s": {rec.name: rec.wall_s for rec in ran},
            "retried": {rec.name: rec.attempts - 1 for rec in ran if rec.attempts > 1},
            "skipped": skipped, "sweep_id": sweep_id}
    if cluster:
        wall |= {"jobs": len(workers), "cluster": cluster, "workers": workers}
    results = {label: [metrics[r.name] for r in req.plan.runs if r.label == label] for label in req.plan.labels}
    table = build_table(sw, results, wall=wall)
    write_json(out / "table.json", table)
    (out / "table.md").write_text(table_markdown(table))
    if req.plots:
        from diffmas.sweep.plots import write_plots

        write_plots(req.plan, results, table, out)
    table["wall"]["with_plots_s"] = time.monotonic() - t0
    write_json(out / "table.json", table)
    _say_findings(table, say)
    say(f"{sw.name}: {total:.1f} s wall for {len(todo)} runs -> {out / 'table.md'}, {tables[0]}")
    return 0


def without_recordings(plan: SweepPlan) -> SweepPlan:
    """``--no-recordings``: every run as if its scenario had ``recorder.enabled = false``."""
    runs = tuple(dataclasses.replace(
        r, scenario=msgspec.structs.replace(r.scenario, recorder=msgspec.structs.replace(r.scenario.recorder,
                                                                                          enabled=False)),
        overrides=r.overrides + ("recorder.enabled=false",)) for r in plan.runs)
    return dataclasses.replace(plan, runs=runs)


def _run_id(sweep_id: str, name: str) -> str:
    run_id = f"sweep-{sweep_id}-{name}"[:64].rstrip("-.")
    check_run_id(run_id)
    return run_id


def _say_findings(table: dict[str, Any], say: Callable[[str], None]) -> None:
    name = table["sweep"]
    s = table.get("summary")
    if s:
        say(f"{name}: MAD {s['mad']:.2f} points, max {s['max_abs_deviation']:.2f} "
            f"({s['max_cell'][0]}, {s['max_cell'][1]}) against Table III")
    f = table["findings"]
    if f["mobile_beats_static"]:
        say(f"{name}: mobile beats static in P_final and P_integ everywhere: "
            f"{'yes' if f['mobile_beats_static_everywhere'] else 'no'}")
    if "best_mobile_P_final" in f:
        say(f"{name}: best mobile by P_final: {f['best_mobile_P_final']} "
            f"({'the largest' if f['best_mobile_is_largest'] else 'not the largest'} group)")
