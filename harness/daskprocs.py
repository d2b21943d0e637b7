"""A real Dask cluster for tests and benches: ``dask scheduler`` and ``dask worker`` processes.

Started with Dask's own commands, as a user would (docs/sweeps.md), bound to explicit
addresses (loopback, or a network namespace's address through ``wrap``), no dashboard,
every wait bounded; :meth:`DaskProcs.stop` ends each process tree it started, by pid.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
Wrap = Callable[[list[str]], list[str]]

START_TIMEOUT_S = 60.0
"""Bound on waiting for the scheduler to listen or the workers to register (s)."""


def dask_command() -> str:
    """The ``dask`` command of this Python's environment."""
    here = Path(sys.executable).parent / "dask"
    found = str(here) if here.exists() else shutil.which("dask")
    if found is None:
        raise RuntimeError("the `dask` command is not installed (pip install 'dask[distributed]')")
    return found


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def descendants(pid: int) -> list[int]:
    """Pids of every process below ``pid`` (children of all its threads), deepest last."""
    out: list[int] = []
    for k in children(pid):
        out += [k, *descendants(k)]
    return out


def run_processes(worker_pid: int) -> list[int]:
    """Pids of the run processes below a Dask worker: everything under its direct children
    (its run server, diffmas.run_server, which forks each run) -- the servers themselves
    stay up between runs."""
    return [p for k in children(worker_pid) for p in descendants(k)]


def children(pid: int) -> list[int]:
    """Pids of the direct children of ``pid`` (of all its threads)."""
    out: list[int] = []
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            out += [int(x) for x in Path(f"/proc/{pid}/task/{tid}/children").read_text().split()]
        except OSError:
            continue
    return out


def kill_tree(pid: int, sig: int = signal.SIGKILL) -> list[int]:
    """Signal ``pid`` and every process below it; return the pids signalled."""
    pids = [pid, *descendants(pid)]
    for p in pids:
        try:
            os.kill(p, sig)
        except ProcessLookupError:
            pass
    return pids


class DaskProcs:
    """One scheduler and its workers; each command's output in ``log_dir``."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: list[subprocess.Popen[bytes]] = []
        self.address = ""
        self._env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")

    def _start(self, name: str, argv: list[str], wrap: Wrap | None) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")
        proc = subprocess.Popen(wrap(argv) if wrap else argv, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=self._env, cwd=self.log_dir)
        log.close()
        self.procs.append(proc)
        return proc

    def scheduler(self, host: str = "127.0.0.1", port: int | None = None, wrap: Wrap | None = None) -> str:
        """Start ``dask scheduler`` on ``host:port``; return its address once it listens."""
        port = port or free_port(host)
        self._start("scheduler", [dask_command(), "scheduler", "--host", host, "--port", str(port),
                                  "--no-dashboard", "--dashboard-address", f"{host}:0"], wrap)
        self.address = f"tcp://{host}:{port}"
        self._wait_log("scheduler", "Scheduler at:")
        return self.address

    def worker(self, name: str, host: str = "127.0.0.1", wrap: Wrap | None = None) -> subprocess.Popen[bytes]:
        """Start ``dask worker ADDRESS --nworkers 1 --nthreads 1`` listening on ``host`` only."""
        return self._start(name, [dask_command(), "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                                  "--host", host, "--name", name,
                                  "--no-dashboard", "--dashboard-address", f"{host}:0",
                                  "--local-directory", str(self.log_dir / name), "--death-timeout", "60"], wrap)

    def _wait_log(self, name: str, text: str) -> None:
        end = time.monotonic() + START_TIMEOUT_S
        path = self.log_dir / f"{name}.log"
        while time.monotonic() < end:
            if text in path.read_text(errors="replace"):
                return
            if any(p.poll() is not None for p in self.procs):
                break
            time.sleep(0.1)
        raise RuntimeError(f"{name} did not start:\n{path.read_text(errors='replace')[-3000:]}")

    def wait_workers(self, n: int, wrap: Wrap | None = None) -> dict[str, int]:
        """Wait (bounded) until ``n`` workers are registered; return {worker address: worker pid}.

        ``wrap``: where the scheduler can be reached from (e.g. inside its namespace); the
        wait then runs there in a Python process of its own.
        """
        if wrap is not None:
            code = ("import json, os, sys\nfrom distributed import Client\n"
                    f"c = Client({self.address!r}, timeout={START_TIMEOUT_S})\n"
                    f"c.wait_for_workers({n}, timeout={START_TIMEOUT_S})\nprint(json.dumps(c.run(os.getpid)))\n")
            proc = subprocess.run(wrap([sys.executable, "-c", code]), capture_output=True, text=True, env=self._env,
                                  timeout=3 * START_TIMEOUT_S)
            if proc.returncode != 0:
                raise RuntimeError(f"{n} workers did not register at {self.address}: {proc.stderr[-2000:]}")
            return json.loads(proc.stdout)
        from distributed import Client

        with Client(self.address, timeout=START_TIMEOUT_S, set_as_default=False) as c:
            end = time.monotonic() + START_TIMEOUT_S
            while True:
                pids = c.run(os.getpid)
                if len(pids) >= n or time.monotonic() > end:
                    break
                time.sleep(0.2)
        if len(pids) < n:
            raise RuntimeError(f"{len(pids)} of {n} workers registered at {self.address}")
        return pids

    def log(self) -> str:
        return "\n".join(f"== {p.name}\n{p.read_text(errors='replace')[-2000:]}"
                         for p in sorted(self.log_dir.glob("*.log")))

    def stop(self, grace_s: float = 5.0) -> None:
        """End every process tree started here: SIGTERM (workers first), SIGKILL after ``grace_s``."""
        trees = {p.pid: [p.pid, *descendants(p.pid)] for p in self.procs}
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        end = time.monotonic() + grace_s
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for pids in trees.values():
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for p in self.procs:
            if p.poll() is None:
                p.wait(timeout=grace_s)
