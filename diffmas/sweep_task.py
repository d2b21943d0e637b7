"""One sweep run on a Dask worker: a fresh ``diffmas run`` process, its outputs returned as bytes.

:func:`run_task` is the function the sweep's client submits (:mod:`diffmas.sweep_cluster`);
it runs in a thread of a ``dask worker`` process. A Dask worker is threaded, so nothing is
forked from it: the run is a new ``python -m diffmas.sweep_task PID run ...`` process (the
``diffmas run`` command line, behind a two-line guard that asks the kernel to SIGTERM it if
the worker dies, as ``diffmas run`` then shuts its run down in order). That process forks
its own router, plant, agents and recorder on this worker's host, on a free loopback port,
exactly as ``diffmas run`` does, into a temporary directory; the task returns every file
it wrote (metrics.json, plots, run.mcap, log.txt) as bytes, so the client needs no file
system shared with the workers, and deletes the directory.

The scenario goes to the worker as its file's text with the run's ``--set`` overrides and
seed, as a user would type the run; the client checks the resolved scenario that comes back.

One run per worker process at a time (a run keeps its host's cores busy): a process-wide
lock, whatever ``--nthreads`` the worker was started with. While the run goes on the task
watches whether its key is still wanted (the client cancels the sweep's tasks on Ctrl-C,
or the scheduler when the client goes away): then it interrupts the run (SIGINT; SIGKILL
to its process group after :data:`ABORT_S`). Each attempt logs a ``start`` and an ``end``
event on the topic ``diffmas-sweep-<sweep id>`` (how the client counts attempts, including
those Dask re-ran after losing a worker).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Optional

_ONE_RUN = threading.Lock()

POLL_S = 0.1
"""How often the task looks at its run and whether it is still wanted (s)."""
ABORT_S = 3.0
"""After interrupting a run (Ctrl-C of the sweep), how long before its processes are killed (s)."""
TIMEOUT_GRACE_S = 30.0
"""After interrupting a run that took longer than its timeout, how long before the kill (s)."""


def topic(sweep_id: str) -> str:
    """The Dask event topic a sweep's tasks log their attempts under."""
    return f"diffmas-sweep-{sweep_id}"


def run_argv(spec: dict[str, Any], scenario: Path, out: Path) -> list[str]:
    """The ``diffmas run`` arguments of a task (the command a user would type)."""
    argv = ["run", str(scenario), "--out", str(out), "--run-id", spec["run_id"], "--quiet"]
    for o in spec["overrides"]:
        argv += ["--set", o]
    if spec["seed"] is not None:
        argv += ["--seed", str(spec["seed"])]
    if not spec["plots"]:
        argv.append("--no-plots")
    return argv


def _worker() -> Any:
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def _wanted(worker: Any, key: Optional[str]) -> bool:
    """Whether this task is still wanted on this worker (not cancelled or released)."""
    if worker is None or key is None:
        return True
    ts = worker.state.tasks.get(key)
    return ts is not None and ts.state not in ("cancelled", "released", "forgotten")


def _log(worker: Any, spec: dict[str, Any], event: str, **extra: Any) -> None:
    if worker is not None:
        worker.log_event(topic(spec["sweep_id"]), {"event": event, "run": spec["name"], "worker": worker.address,
                                                   "host": socket.gethostname(), **extra})


def run_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one planned run; return ``{"status", "files", "host", "worker", "wall_s", "why"}``.

    ``spec`` (plain data): ``name``, ``sweep_id``, ``run_id``, ``scenario_name`` and
    ``scenario_text`` (the scenario file), ``overrides``, ``seed``, ``plots``,
    ``run_timeout`` (wall s). ``status`` is the run's exit status (0: done; 130:
    interrupted); ``files`` maps each output's path (relative to the run's directory) to
    its bytes -- the log too when the run failed.
    """
    with _ONE_RUN:
        return _run(spec)


def _run(spec: dict[str, Any]) -> dict[str, Any]:
    from distributed.worker import thread_state

    worker = _worker()
    key = getattr(thread_state, "key", None)
    t0 = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix=f"diffmas-{spec['name']}-"))
    try:
        scenario = tmp / spec["scenario_name"]
        scenario.write_text(spec["scenario_text"])
        out = tmp / "out"
        out.mkdir()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(out / "log.txt", "wb") as log:
            # A new session: the worker's terminal (its Ctrl-C) does not reach the run;
            # the task interrupts it. No preexec_fn: the fork/exec stays in C.
            proc = subprocess.Popen([sys.executable, "-m", "diffmas.sweep_task", str(os.getpid()),
                                     *run_argv(spec, scenario, out)], stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True, cwd=tmp, env=env)
        _log(worker, spec, "start", key=key, pid=proc.pid)
        why = _watch(proc, spec, worker, key, t0)
        status = proc.returncode
        files = {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
        _log(worker, spec, "end", key=key, status=status)
        return {"status": status, "files": files, "host": socket.gethostname(),
                "worker": worker.address if worker is not None else "", "wall_s": time.monotonic() - t0,
                "why": why or (f"failed with status {status}" if status else "")}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _watch(proc: subprocess.Popen[bytes], spec: dict[str, Any], worker: Any, key: Optional[str],
           t0: float) -> str:
    """Wait for the run; interrupt it when unwanted or over time. Returns why it was stopped ('')."""
    why, kill_at = "", None
    while proc.poll() is None:
        time.sleep(POLL_S)
        now = time.monotonic()
        if not why and not _wanted(worker, key):
            why, kill_at = "interrupted (the sweep was cancelled)", now + ABORT_S
        elif not why and now - t0 > spec["run_timeout"]:
            why, kill_at = f"timed out after {spec['run_timeout']:.0f} s", now + TIMEOUT_GRACE_S
        else:
            if kill_at is not None and now > kill_at:
                _signal_group(proc, signal.SIGKILL)
            continue
        _signal_group(proc, signal.SIGINT)
    return why


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    """Signal the run's ``diffmas run`` process (SIGINT) or its whole session (SIGKILL)."""
    try:
        if sig == signal.SIGKILL:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
    except ProcessLookupError:
        pass


def _main(argv: list[str]) -> int:
    """``python -m diffmas.sweep_task PARENT_PID run ...``: ``diffmas run`` that dies with its worker."""
    from .procs import _die_with_parent

    _die_with_parent()
    if os.getppid() != int(argv[0]):  # the worker died before the kernel was asked
        return 1
    from .cli import main

    return main(argv[1:])


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
