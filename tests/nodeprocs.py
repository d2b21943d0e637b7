"""Node commands (``python -m diffmas VERB ...``) started by a test or bench, ended by pid.

Every command's output goes to one log file (a pipe nobody reads could fill up and
block the node); :meth:`NodeProcs.stop_all` ends whatever is still running —
SIGTERM, then SIGKILL after a grace period — and is safe to call from a finalizer.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Callable, Sequence

ROOT = Path(__file__).resolve().parent.parent


class NodeProcs:
    """The node processes of one run; ``wrap`` turns an argv into the one to start
    (e.g. :meth:`netns.Lan.exec_argv` bound to a role, to run it in a namespace)."""

    def __init__(self, log_path: Path) -> None:
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w")
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, *args: str, wrap: Callable[[list[str]], list[str]] | None = None) -> subprocess.Popen[str]:
        """Start ``python -m diffmas ARGS`` (through ``wrap`` if given); return its Popen."""
        argv = [sys.executable, "-m", "diffmas", *args]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.Popen(wrap(argv) if wrap else argv, env=env, text=True,
                                stdout=self._log, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def wait_all(self, procs: Sequence[subprocess.Popen[str]], timeout_s: float) -> list[int]:
        """Exit statuses of ``procs``, each waited for at most ``timeout_s``."""
        return [p.wait(timeout=timeout_s) for p in procs]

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
