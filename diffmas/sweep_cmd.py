"""``diffmas sweep SWEEP.toml``: many scenario runs, one comparison table and its plots.

Shaped like ``diffmas run`` (a ros2cli verb): ``add_arguments``, a pure ``validate`` that
loads the sweep file and every run's scenario and rejects bad input before anything
starts (exit 2, naming file, key and value), and ``main`` returning the exit status.

Each run is carried out by :func:`diffmas.execute.execute` -- the code path of
``diffmas run`` -- in a worker process forked from this one, so each run's outputs land in
``DIR/runs/<name>/`` exactly as ``diffmas run --out DIR/runs/<name>`` writes them (plus
the run's ``log.txt``). Up to ``jobs`` workers run at once; each run forks its own router
on its own free loopback port under its own run id, so concurrent runs never cross-talk.
The longest runs (most robots) start first, but two large runs (>= LARGE_RUN_AGENTS
agents) never run together: measured, a large run keeps both cores busy by itself while
the small ones are bound by lockstep round trips (docs/reproduction.md, "Wall time").
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .verbs import BadInput, Exit, guard, out_dir

if TYPE_CHECKING:
    from .request import RunRequest
    from .sweep import PlannedRun, SweepPlan


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="sweep TOML file (e.g. scenarios/paper/grouping.toml)")
    p.add_argument("--out", default=None, help="output directory (default out/<sweep name>)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="runs at once (default: the sweep file's jobs)")
    p.add_argument("--inprocess", action="store_true",
                   help="run every scenario over the in-memory bus (equal to the process runs to 1e-9)")
    p.add_argument("--no-plots", action="store_true", help="skip all PNG plots (per run and comparison)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=main)


@dataclass(frozen=True)
class SweepRequest:
    plan: SweepPlan
    out: Path
    jobs: int
    inprocess: bool
    plots: bool
    runs: tuple[tuple[PlannedRun, RunRequest], ...]


def validate(args: argparse.Namespace) -> SweepRequest:
    """Load the sweep and every run's scenario; raise SweepError/ScenarioError/BadInput."""
    from bus.keys import check_run_id

    from .assembly import assemble
    from .request import RunRequest
    from .sweep import load_sweep, plan_sweep, run_name

    sweep = load_sweep(args.sweep)
    plan = plan_sweep(sweep, args.sweep)
    jobs = sweep.jobs if args.jobs is None else args.jobs
    if not 1 <= jobs <= 16:
        raise BadInput(f"--jobs {jobs}: must be in [1, 16]")
    out = Path(args.out) if args.out else Path("out") / run_name(sweep.name)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a directory")
    runs = []
    for r in plan.runs:
        run_id = f"sweep-{r.name}-{os.getpid()}"[-64:].lstrip("-.")
        check_run_id(run_id)
        runs.append((r, RunRequest(r.scenario, assemble(r.scenario), out / "runs" / r.name, run_id, None)))
    inprocess = bool(args.inprocess) or sweep.runner == "inprocess"
    return SweepRequest(plan, out, jobs, inprocess, sweep.plots.enabled and not args.no_plots, tuple(runs))


@guard
def main(args: argparse.Namespace) -> int:
    from .output import write_json
    from .sweep import build_table, table_markdown

    req = validate(args)
    out_dir(req.out)
    out_dir(req.out / "runs")
    say = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    sw = req.plan.sweep
    how = "in-process" if req.inprocess else "over processes"
    say(f"diffmas sweep {sw.name}: {len(req.runs)} runs, {req.jobs} at a time, {how} -> {req.out}")
    t0 = time.monotonic()
    try:
        results, elapsed, retried = run_all(req, say)
    except RunFailed as exc:
        print(f"diffmas sweep: {exc}", file=sys.stderr)
        return Exit.FAIL
    total = time.monotonic() - t0
    wall = {"total_s": total, "runs": len(req.runs), "jobs": req.jobs,
            "runner": "inprocess" if req.inprocess else "processes", "per_run_s": elapsed, "retried": retried}
    table = build_table(sw, results, wall=wall)
    write_json(req.out / "table.json", table)
    (req.out / "table.md").write_text(table_markdown(table))
    if req.plots:
        from .sweep_plots import write_plots

        write_plots(req.plan, results, table, req.out)
    table["wall"]["with_plots_s"] = time.monotonic() - t0
    write_json(req.out / "table.json", table)
    s = table.get("summary")
    if s:
        say(f"{sw.name}: MAD {s['mad']:.2f} points, max {s['max_abs_deviation']:.2f} "
            f"({s['max_cell'][0]}, {s['max_cell'][1]}) against Table III")
    f = table["findings"]
    if f["mobile_beats_static"]:
        say(f"{sw.name}: mobile beats static in P_final and P_integ everywhere: "
            f"{'yes' if f['mobile_beats_static_everywhere'] else 'no'}")
    if "best_mobile_P_final" in f:
        say(f"{sw.name}: best mobile by P_final: {f['best_mobile_P_final']} "
            f"({'the largest' if f['best_mobile_is_largest'] else 'not the largest'} group)")
    say(f"{sw.name}: {total:.1f} s wall for {len(req.runs)} runs -> {req.out / 'table.md'}")
    return Exit.OK


class RunFailed(RuntimeError):
    pass


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _worker(rreq: RunRequest, inprocess: bool, plots: bool) -> int:
    """Body of a forked worker: one run through diffmas.execute, its output to log.txt."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)  # as `diffmas run` does: shut the run down in order
    rreq.out.mkdir(parents=True, exist_ok=True)
    with open(rreq.out / "log.txt", "w") as log:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
    # Whatever sys.stdout/stderr were (a terminal, a test's capture), write to the log.
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    from .execute import execute

    try:
        code = execute(rreq, inprocess=inprocess, quiet=True, shuffle=None, plots=plots)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return Exit.INTERRUPTED
    if code == 0:
        m = json.loads((rreq.out / "metrics.json").read_text())
        print(f"{rreq.scenario.name}: P_max {m['P_max']:.4f} at {m['t_max']:.3f} s, P_final {m['P_final']:.4f}, "
              f"P_integ {m['P_integ']:.4f}; {m['agent_processes']} agent process(es); "
              f"{m['wall_s']['total']:.2f} s wall", file=sys.stderr)
    return code


def _cost(r: PlannedRun) -> float:
    """Relative cost of a run, for longest-first scheduling: agents x ticks, plus a fixed part."""
    s = r.scenario
    ticks = max(1, (s.steps - s.start_step) // max(1, s.period_steps))
    return (s.n_agents + 4) * ticks + 0.02 * s.steps * s.plant.intervals ** 2 / 900


LARGE_RUN_AGENTS = 32
"""Runs with at least this many agents do not run at the same time as each other."""


def _large(r: PlannedRun) -> bool:
    return r.scenario.n_agents >= LARGE_RUN_AGENTS


def _tail(path: Path, lines: int = 12) -> str:
    try:
        text = path.read_text(errors="replace").rstrip().splitlines()
    except OSError:
        return "(no log)"
    return "\n".join("    " + x for x in text[-lines:])


def run_all(req: SweepRequest, say: Any) -> tuple[dict[str, list[dict[str, Any]]], dict[str, float], dict[str, int]]:
    """Run every planned run, at most ``req.jobs`` at once; return metrics per row label,
    wall seconds per run and how often each retried run was retried.

    A run that fails, or has no result after the sweep's ``run_timeout`` (it is then
    interrupted: SIGINT, an orderly shutdown), is started again up to ``retries`` times
    (its earlier log is kept as ``log.attemptN.txt``); after that the sweep stops the other
    runs and raises RunFailed.
    """
    from . import execute as _execute  # noqa: F401  - import zenoh & co. once, before forking workers
    from .procs import Supervisor

    if req.plots:  # and matplotlib: every worker plots its run
        from . import plots as _plots  # noqa: F401

        _plots._pyplot()

    pending = sorted(req.runs, key=lambda x: _cost(x[0]), reverse=True)
    sw = req.plan.sweep
    # One Supervisor per worker: each worker leads its own process group (a group whose
    # leader has exited cannot be joined, and workers end in any order).
    active: dict[int, tuple[PlannedRun, RunRequest, float, Supervisor]] = {}
    elapsed: dict[str, float] = {}
    attempts: dict[str, int] = {}
    timed_out: dict[int, float] = {}
    """Worker pid -> when it was interrupted for taking too long."""
    done = 0
    log = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    try:
        while pending or active:
            while pending and len(active) < req.jobs:
                # Longest first, but one large run at a time: a large run keeps the
                # cores busy by itself, the small ones are latency-bound and fill in.
                large_active = any(_large(r) for r, _, _, _ in active.values())
                pick = next((k for k, (r, _) in enumerate(pending) if not (large_active and _large(r))), None)
                if pick is None:
                    break
                run, rreq = pending.pop(pick)
                attempts[run.name] = attempts.get(run.name, 0) + 1
                sup = Supervisor(log=log)
                child = sup.spawn(f"sweep-{run.name}", lambda rreq=rreq: _worker(rreq, req.inprocess, req.plots))
                active[child.pid] = (run, rreq, time.monotonic(), sup)
            now = time.monotonic()
            for pid, (run, _, started, sup) in active.items():
                if pid not in timed_out and now - started > sw.run_timeout:
                    timed_out[pid] = now  # an orderly stop: the worker shuts its run down
                    say(f"  {run.label}: no result after {sw.run_timeout:.0f} s; interrupting it")
                    sup.signal_all(signal.SIGINT)
                elif pid in timed_out and now - timed_out[pid] > 30.0:
                    sup.signal_all(signal.SIGKILL)  # its children die with it (PR_SET_PDEATHSIG)
            ended = [c for _, _, _, sup in list(active.values()) for c in sup.reap()]
            if not ended:
                time.sleep(0.05)
                continue
            for c in ended:
                run, rreq, started, _ = active.pop(c.pid)
                dt = time.monotonic() - started
                why = f"timed out after {sw.run_timeout:.0f} s" if c.pid in timed_out else f"failed with status {c.status}"
                if c.status != 0 or c.pid in timed_out:
                    logf = rreq.out / "log.txt"
                    if attempts[run.name] <= sw.retries:
                        kept = rreq.out / f"log.attempt{attempts[run.name]}.txt"
                        if logf.exists():
                            logf.replace(kept)
                        say(f"  {run.label}: {why}; starting it again (its log: {kept})")
                        pending.insert(0, (run, rreq))
                        continue
                    raise RunFailed(f"run {run.label!r} ({run.name}) {why}"
                                    f"{' after ' + str(attempts[run.name]) + ' attempts' if attempts[run.name] > 1 else ''}"
                                    f"; its log, {logf}:\n{_tail(logf)}")
                elapsed[run.name] = dt
                done += 1
                say(f"  [{done}/{len(req.runs)}] {run.label}{'' if run.seed is None else f' seed {run.seed}'}: "
                    f"{run.scenario.n_agents} agents, {dt:.1f} s")
    finally:
        # Interrupted (or a run failed): stop the other runs in order. A SIGINT that lands
        # while a worker is forking is lost (Python drops a KeyboardInterrupt raised in an
        # at-fork handler), so shutdown() repeats it after the grace period, then escalates.
        sups = [sup for _, _, _, sup in active.values()]
        for sup in sups:
            sup.signal_all(signal.SIGINT)
        for sup in sups:
            sup.shutdown(grace=10.0)
    retried = {name: n - 1 for name, n in attempts.items() if n > 1}
    results: dict[str, list[dict[str, Any]]] = {label: [] for label in req.plan.labels}
    for run, rreq in req.runs:  # in file order, seeds in order
        try:
            results[run.label].append(json.loads((rreq.out / "metrics.json").read_text()))
        except (OSError, ValueError) as exc:
            raise RunFailed(f"run {run.label!r}: cannot read {rreq.out / 'metrics.json'}: {exc}") from None
    return results, elapsed, retried
