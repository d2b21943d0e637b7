"""Carries out a validated run request (:mod:`diffmas.run.request`): in-process or over real processes."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from diffmas.bus.keys import Keys
from diffmas.bus.runner import mark
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.exits import Exit
from diffmas.report.metrics import metrics_json
from diffmas.report.output import write_json
from diffmas.report.plot_worker import start_plot_worker, write_run_plots
from diffmas.run.heap import keep_freed_memory
from diffmas.run.inprocess import run_inprocess
from diffmas.run.launcher import LaunchError, LaunchOptions, launch
from diffmas.run.request import RunRequest, run_metadata, run_spec
from diffmas.run.watch import RobotWatch, outcome_line

REFRESH_S = 0.1
"""Wall seconds between redraws of the progress bar."""


def _progress(quiet: bool) -> tuple[Callable[[float, float], None] | None, Callable[[], None]]:
    if quiet:
        return None, lambda: None
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    # No auto-refresh: its thread would be running when the launcher forks the nodes. The bar
    # is redrawn as status arrives instead, at most every REFRESH_S.
    bar = Progress(TextColumn("[bold]diffmas[/] sim t"), BarColumn(), TextColumn("{task.completed:.2f}/{task.total:.2f} s"),
                   TimeElapsedColumn(), transient=True, redirect_stdout=False, auto_refresh=False)
    task = bar.add_task("run", total=1.0)
    bar.start()
    drawn = [0.0]

    def update(t: float, duration: float) -> None:
        now = time.monotonic()
        refresh = now - drawn[0] >= REFRESH_S
        if refresh:
            drawn[0] = now
        bar.update(task, completed=t, total=duration, refresh=refresh)

    return update, bar.stop


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def execute(req: RunRequest, *, inprocess: bool, quiet: bool, shuffle: int | None, plots: bool) -> int:
    t0 = time.monotonic()
    mark("run.t0")
    s = req.scenario
    mcap = req.out / "run.mcap"
    # Forked first, before the progress bar's thread and the launcher's forks and session.
    worker = start_plot_worker(s, req.out) if plots else None
    update, stop = _progress(quiet)

    def phase(msg: str) -> None:
        if not quiet:
            print(f"diffmas run: {msg}", file=sys.stderr, flush=True)

    try:
        if inprocess:
            keep_freed_memory()  # as the plant process does (diffmas.heap)
            t_start = time.monotonic()
            hub = MemoryHub()
            RobotWatch(MemoryBus(hub), Keys(req.run_id), _say)  # drops and refusals said as they happen
            result = run_inprocess(req.assembly, req.run_id, hub=hub)
            wall = {"startup": t_start - t0, "sim": time.monotonic() - t_start}
            processes = 1
        else:
            spec = run_spec(s)
            opts = LaunchOptions(run_id=req.run_id, listen=req.listen,
                                 record=mcap if s.recorder.enabled else None, spec=spec,
                                 metadata=run_metadata(req, spec), shuffle=shuffle, progress=update,
                                 phase=phase, view=req.foxglove, view_linger=req.foxglove_linger,
                                 external=req.external, external_timeout=req.external_timeout,
                                 agents_per_process=req.agents_per_process,
                                 # The plot worker gets the result as soon as it is complete
                                 # and works out its metrics and draws while the nodes end;
                                 # the launcher only pickles it (docs/performance.md).
                                 on_complete=worker.send_result if worker is not None else None)
            launched = launch(req.assembly, opts, s.duration)
            result = launched.result
            wall = {"startup": launched.wall["startup"], "sim": launched.wall["sim"]}
            processes = len(set(launched.agent_pids.values()))
    except LaunchError as exc:
        stop()
        if worker is not None:
            worker.close()
        print(outcome_line(None, error=str(exc)), file=sys.stderr)
        return Exit.FAIL
    except BaseException:  # Ctrl-C: the launcher has ended its children; leave the terminal clean
        stop()
        if worker is not None:
            worker.close()
        raise
    stop()
    mark("run.launched")
    if result.done is not None and result.done.reason.startswith("fault: "):
        # A controller failed: the run stopped there (its recording is finalised).
        print(outcome_line(result.done), file=sys.stderr)
        if worker is not None:
            worker.close()
        return Exit.FAIL
    wall["total"] = time.monotonic() - t0
    metrics: dict[str, Any] = metrics_json(result, s, agent_processes=processes, wall=wall)
    mark("run.metrics")
    drawn = True
    if plots:
        phase("writing plots")
        try:
            if worker is None:
                write_run_plots(metrics, s, req.out)
            elif worker.sent:  # over processes, as soon as the result was complete
                drawn = worker.wait()
            else:
                drawn = worker.draw(metrics)
        finally:
            if worker is not None:
                worker.close()
    mark("run.plots")
    metrics["wall_s"]["total"] = time.monotonic() - t0
    write_json(req.out / "metrics.json", metrics)
    mark("run.written")
    if not drawn:
        print(outcome_line(None, error=f"the plot worker failed; plots in {req.out} are missing"), file=sys.stderr)
        return Exit.FAIL
    if not quiet:
        print(f"{s.name}: P_max {metrics['P_max']:.4f} at {metrics['t_max']:.3f} s, P_final {metrics['P_final']:.4f}, "
              f"P_integ {metrics['P_integ']:.4f}; {processes} agent process(es); "
              f"{metrics['wall_s']['total']:.2f} s wall → {req.out}", file=sys.stderr)
    if not quiet or (result.done is not None and result.done.dropped):  # faults are said even when quiet
        print(outcome_line(result.done), file=sys.stderr)
    return Exit.OK
