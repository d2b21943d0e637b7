"""The sweep's runs on a Dask cluster (``diffmas sweep SWEEP --cluster tcp://HOST:8786``).

Dask distributed carries the runs: each planned run is one task
(:func:`diffmas.sweep.task.run_task`) submitted to the scheduler at ``--cluster``; a worker
runs it as a fresh ``diffmas run`` process on its own host and sends every output back as
bytes, which this client writes into the run's in-progress directory before the sweep
commits it (:mod:`diffmas.sweep.resume`). Workers are the user's, started with Dask's own
commands (``dask scheduler``; ``dask worker tcp://HOST:8786 --nworkers 1 --nthreads 1``;
docs/sweeps.md).

Faults:

* a scheduler that cannot be reached within :data:`CONNECT_TIMEOUT_S`, or that has no
  worker within :data:`WORKERS_TIMEOUT_S`: :class:`~diffmas.cli.verbs.BadInput` naming the
  address (exit 2);
* a worker lost mid-run (killed, its host gone): Dask runs the task again on another
  worker (the scheduler's ``allowed-failures``); the client counts each attempt from the
  task's ``start`` events, so the retry shows in ``table.json`` ``wall.retried``;
* a run that fails (or that Dask gave up on) is submitted again, preferably to another
  worker, up to the sweep's ``retries`` times; then the sweep records it as failed and
  carries on with the others;
* Ctrl-C: every task of this sweep is cancelled; each worker interrupts its run, and the
  client waits (at most :data:`ABORT_WAIT_S`) for the runs' ``end`` events.

Task keys, run ids and the event topic carry a per-sweep id, so two sweeps on one cluster
never mix their runs; each sweep's outputs come back to its own client only.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from diffmas.exits import BadInput, interrupted
from diffmas.sweep.local import keep_attempt_log, log_tail, run_cost
from diffmas.sweep.plan import PlannedRun, Sweep
from diffmas.sweep.progress import Progress
from diffmas.sweep.task import run_task, topic

if TYPE_CHECKING:
    from diffmas.run.request import RunRequest

CONNECT_TIMEOUT_S = 10.0
"""How long the client tries to reach the scheduler before exit 2."""
WORKERS_TIMEOUT_S = 20.0
"""How long the client waits for the scheduler to have a worker before exit 2."""
POLL_S = 0.1
"""How often the client looks for finished tasks and attempt events (s)."""
ABORT_WAIT_S = 4.0
"""On Ctrl-C, how long the client waits for its runs on the workers to stop."""


def check_address(address: str) -> str:
    """A scheduler address ``tcp://HOST:PORT`` (or ``tls://``); BadInput naming it otherwise."""
    try:
        u = urlsplit(address)
        port = u.port
    except ValueError as exc:
        raise BadInput(f"--cluster {address}: {exc}") from None
    if u.scheme not in ("tcp", "tls") or not u.hostname or port is None or u.path not in ("", "/"):
        raise BadInput(f"--cluster {address}: not a Dask scheduler address; expected tcp://HOST:PORT "
                       "(e.g. tcp://127.0.0.1:8786)")
    return address


def connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address`` that has at least one worker; BadInput if not."""
    from distributed import Client

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise BadInput(f"--cluster {address}: cannot reach the Dask scheduler within "
                       f"{CONNECT_TIMEOUT_S:.0f} s ({type(exc).__name__}: {exc})") from None
    try:
        client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
    except TimeoutError:
        client.close()
        raise BadInput(f"--cluster {address}: the scheduler has no worker after {WORKERS_TIMEOUT_S:.0f} s; start "
                       f"some with `dask worker {address} --nworkers 1 --nthreads 1`") from None
    return client


def task_spec(run: PlannedRun, rreq: RunRequest, *, sweep: Sweep, sweep_id: str, plots: bool) -> dict[str, Any]:
    """What a worker needs to run ``run`` as ``diffmas run`` would (plain data, see run_task)."""
    path = Path(run.scenario_file)
    return {"name": run.name, "sweep_id": sweep_id, "run_id": rreq.run_id, "scenario_name": path.name,
            "scenario_text": path.read_text(), "overrides": list(run.overrides), "seed": run.seed, "plots": plots,
            "run_timeout": sweep.run_timeout, "agents_per_process": rreq.agents_per_process}


@dataclass
class _Attempt:
    run: PlannedRun
    rreq: RunRequest
    spec: dict[str, Any]
    n: int
    """Submissions of this run so far (1 for the first)."""


def run_cluster(address: str, todo: Sequence[tuple[PlannedRun, RunRequest]], *, sweep: Sweep, sweep_id: str,
                plots: bool, progress: Progress, finish: Callable[..., None],
                client: Any = None) -> list[str]:
    """Run every ``(run, request)`` of ``todo`` on the cluster and ``finish`` each (as
    :func:`diffmas.sweep.local.run_local` does); return the addresses of the workers used."""
    from distributed import KilledWorker

    own = client is None
    client = connect(address) if own else client
    for w, info in client.scheduler_info()["workers"].items():
        if info.get("nthreads", 1) > 1:  # the task's lock keeps it to one run; the others wait there
            progress.say(f"  {w} has {info['nthreads']} threads: it runs one run at a time all the same, and "
                         "runs queued there wait; start workers with --nworkers 1 --nthreads 1")
    events: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
    client.subscribe_topic(topic(sweep_id), lambda ev: events.put(ev[1]))
    live: dict[str, int] = {}
    """Run name -> start events seen, less end events (its attempts running now)."""
    starts: dict[str, int] = {}

    def drain() -> None:
        while True:
            try:
                ev = events.get_nowait()
            except queue.Empty:
                return
            name = str(ev.get("run"))
            if ev.get("event") == "start":
                starts[name] = starts.get(name, 0) + 1
                if starts[name] > submitted.get(name, 0):  # Dask ran it again: its worker was lost
                    live[name] = 0
                    progress.retry(name, f"its worker was lost; Dask runs it again on {ev.get('worker')}")
                live[name] = live.get(name, 0) + 1
                progress.started(name)
            elif ev.get("event") == "end":
                live[name] = max(0, live.get(name, 0) - 1)

    def attempts(name: str) -> int:
        """Attempts of a run: its start events (a task Dask re-ran after losing a worker counts)."""
        drain()
        seen = sum(1 for _, ev in client.get_events(topic(sweep_id))
                   if ev.get("event") == "start" and ev.get("run") == name)
        return max(seen, starts.get(name, 0), 1)

    futures: dict[Any, _Attempt] = {}
    submitted: dict[str, int] = {}
    """Run name -> the starts expected from this client's submissions (more: Dask re-ran one)."""

    def submit(att: _Attempt, avoid: str | None = None) -> None:
        workers = None
        if avoid:
            workers = [w for w in client.scheduler_info()["workers"] if w != avoid] or None
        f = client.submit(run_task, att.spec, key=f"diffmas-run-{sweep_id}-{att.run.name}-{att.n}", pure=False,
                          priority=int(run_cost(att.run)), workers=workers,
                          allow_other_workers=workers is not None)
        futures[f] = att
        drain()
        submitted[att.run.name] = starts.get(att.run.name, 0) + 1  # the start this submission will log

    used: set[str] = set()
    try:
        for run, rreq in todo:
            submit(_Attempt(run, rreq, task_spec(run, rreq, sweep=sweep, sweep_id=sweep_id, plots=plots), 1))
        while futures:
            if interrupted():  # an interrupt a finaliser swallowed (verbs.INTERRUPTS)
                raise KeyboardInterrupt
            drain()
            done = [f for f in futures if f.done()]
            if not done:
                time.sleep(POLL_S)
                continue
            for f in done:
                att = futures.pop(f)
                _collect(f, att, KilledWorker, progress, finish, attempts, submit, sweep, used)
    except BaseException:
        # Ctrl-C (or a failure here): cancel this sweep's tasks; the workers interrupt
        # their runs; wait a bounded time for them to say their runs have stopped.
        client.cancel(list(futures), force=True)
        end = time.monotonic() + ABORT_WAIT_S
        while time.monotonic() < end:
            drain()
            if not any(live.values()):
                break
            time.sleep(0.05)
        raise
    finally:
        try:
            client.unsubscribe_topic(topic(sweep_id))
        except (KeyError, ValueError):
            pass
        if own:
            client.close(timeout=2)
    return sorted(used)


def _collect(f: Any, att: _Attempt, killed_worker: type[BaseException], progress: Progress, finish: Callable[..., None],
             attempts: Callable[[str], int], submit: Callable[..., None], sweep: Sweep, used: set[str]) -> None:
    """One finished task: write its files and finish the run, or submit it again, or fail it."""
    run, d = att.run, att.rreq.out
    t0 = time.monotonic()
    worker = ""
    try:
        res = f.result()
    except killed_worker as exc:
        why, log = f"lost its worker every time Dask ran it ({exc})", ""
    except Exception as exc:  # the task itself raised on the worker
        why, log = f"failed on its worker: {type(exc).__name__}: {exc}", ""
    else:
        worker = res["worker"]
        d.mkdir(parents=True, exist_ok=True)
        for rel, data in res["files"].items():
            p = d / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        used.add(worker)
        n = attempts(run.name)
        if res["status"] == 0:
            finish(run, ok=True, attempts=n, wall_s=res["wall_s"] + time.monotonic() - t0, host=res["host"],
                   worker=worker)
            return
        why, log = f"{res['why']} on {res['host']} ({worker})", log_tail(d / "log.txt")
    n = att.n
    if n <= sweep.retries:
        kept = keep_attempt_log(d, n)
        progress.retry(run.name, f"{run.label}: {why}" + (f" (its log: {kept.name})" if kept.exists() else ""))
        submit(_Attempt(run, att.rreq, att.spec, n + 1), avoid=worker or None)
        return
    finish(run, ok=False, attempts=attempts(run.name), wall_s=time.monotonic() - t0, host=res["host"] if worker else "",
           worker=worker, why=f"{why}{f' after {n} attempts' if n > 1 else ''}", log=log)
