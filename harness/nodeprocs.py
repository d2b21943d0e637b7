"""Node commands (``python -m diffmas VERB ...``) started by a test or bench, ended by pid.

Every command's output goes to one log file (a pipe nobody reads could fill up and
block the node); :meth:`NodeProcs.stop_all` ends whatever is still running —
SIGTERM, then SIGKILL after a grace period — and is safe to call from a finalizer.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

Wrap = Callable[[list[str]], list[str]]
"""Turns a command's argv into the one to start (e.g. run it inside a namespace)."""


class NodeProcs:
    """The node processes of one run, all logged to ``log_path``."""

    def __init__(self, log_path: Path) -> None:
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w")
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, *args: str, wrap: Wrap | None = None) -> subprocess.Popen[str]:
        """Start ``python -m diffmas ARGS`` (through ``wrap`` if given); return its Popen."""
        argv = [sys.executable, "-m", "diffmas", *args]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.Popen(wrap(argv) if wrap else argv, env=env, text=True,
                                stdout=self._log, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def stop_all(self, grace_s: float = 5.0) -> None:
        """End every process still running (SIGTERM, SIGKILL after ``grace_s``); close the log."""
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=grace_s)
        if not self._log.closed:
            self._log.close()


@dataclass
class SplitRun:
    """The processes of one run started one node command each (see :func:`start_split_run`)."""

    router: subprocess.Popen[str]
    agents: list[subprocess.Popen[str]]
    recorder: subprocess.Popen[str] | None
    plant: subprocess.Popen[str]

    def statuses(self, timeout_s: float) -> list[int]:
        """Exit statuses of the plant, then the agent groups and the recorder (the router
        serves until it is ended), each waited for at most ``timeout_s``."""
        rest = [*self.agents, *([self.recorder] if self.recorder else [])]
        return [self.plant.wait(timeout=timeout_s), *(p.wait(timeout=timeout_s) for p in rest)]


def start_split_run(nodes: NodeProcs, scenario: str, sets: Sequence[str], *, endpoint: str, run_id: str,
                    out: Path, agent_groups: Sequence[Sequence[int]], recorder: Path | None = None,
                    where: Callable[[str], Wrap | None] = lambda role: None,
                    router_args: Sequence[str] = (), client_args: Sequence[str] = (),
                    agent_args: Sequence[str] = (), deadline_s: float = 90.0) -> SplitRun:
    """Start a router, one ``agent`` command per group of ids, optionally a recorder,
    and the plant (last; it writes ``out/metrics.json``), as one would on several hosts.

    ``where(role)`` wraps each command for where it runs — roles ``"router"``,
    ``"plant"`` (also the recorder's) and ``"agents-K"`` for group K; None runs it here.
    ``router_args`` / ``client_args`` are extra flags (e.g. ``--zenoh-config FILE``),
    ``agent_args`` the agent commands' own (``--agents-per-process K``).
    """
    common = ["--connect", endpoint, "--run-id", run_id, "--deadline", str(deadline_s), *client_args]
    router = nodes.start("router", "--listen", endpoint, "--run-id", run_id, "--deadline", str(deadline_s),
                         *router_args, wrap=where("router"))
    agents = [nodes.start("agent", scenario, *sets, *common, *agent_args, *[a for i in ids for a in ("--id", str(i))],
                          wrap=where(f"agents-{k}")) for k, ids in enumerate(agent_groups)]
    rec = None
    if recorder is not None:
        rec = nodes.start("recorder", *common, "-o", str(recorder), wrap=where("plant"))
    plant = nodes.start("plant", scenario, *sets, *common, "--out", str(out),
                        *(["--with-recorder"] if recorder is not None else []), wrap=where("plant"))
    return SplitRun(router, agents, rec, plant)
