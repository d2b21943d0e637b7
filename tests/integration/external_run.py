"""A ``diffmas run --external ...`` and the outside agents a test starts for it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.helpers import ROOT


class External:
    """``diffmas run --external ...`` and the agents the test starts for it, all ended by pid."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        # PYTHONFAULTHANDLER: an agent stopped by SIGABRT (a failed run) says where it was.
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                   PYTHONFAULTHANDLER="1")
        self.env = env
        self.agent_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONFAULTHANDLER": "1"}
        self.out = tmp_path / "ext"
        # The run's output (its children's too) goes to files: a pipe nobody reads while the
        # run goes on would fill and stall the router.
        self.stdout, self.stderr = tmp_path / "run.out", tmp_path / "run.err"
        with open(self.stdout, "w") as out, open(self.stderr, "w") as err:
            self.run = subprocess.Popen([sys.executable, "-m", "diffmas", "run", *args, "--out", str(self.out),
                                         "--no-plots", "--quiet"], stdout=out, stderr=err,
                                        stdin=subprocess.DEVNULL, text=True, cwd=ROOT, env=env)
        self.agents: list[subprocess.Popen[str]] = []
        self.endpoint, self.run_id = self._announced(timeout=120)

    def _announced(self, timeout: float) -> tuple[str, str]:
        end, found = time.monotonic() + timeout, {}
        while len(found) < 2 and time.monotonic() < end and self.run.poll() is None:
            for line in self.stdout.read_text().splitlines():
                if line.startswith("diffmas run: router "):
                    found["endpoint"] = line.split()[-1]
                if line.startswith("diffmas run: run id "):
                    found["run"] = line.split()[-1]
            time.sleep(0.1)
        assert len(found) == 2, f"no endpoint/run id announced: {found}; stderr: {self.stderr.read_text()}"
        return found["endpoint"], found["run"]

    def start(self, script: Path, agent: int, *extra: str) -> subprocess.Popen[str]:
        """Start ``script ENDPOINT RUN AGENT EXTRA...``; its stdout and stderr go to files
        (:meth:`output`), so a chatty agent never blocks on a full pipe."""
        n = len(self.agents)
        with open(self.out.parent / f"agent{n}.out", "w") as out, open(self.out.parent / f"agent{n}.err", "w") as err:
            # Outside the repository, with nothing of it on the path: an agent needs none of diffmas.
            p = subprocess.Popen([sys.executable, str(script), self.endpoint, self.run_id, str(agent), *extra],
                                 stdout=out, stderr=err, stdin=subprocess.DEVNULL, text=True, cwd=self.out.parent,
                                 env=self.agent_env)
        self.agents.append(p)
        return p

    def started(self, p: subprocess.Popen[str], line: str, timeout: float = 60) -> None:
        """Wait until agent ``p`` has written ``line`` to its stderr (bounded)."""
        end = time.monotonic() + timeout
        while line not in self.output(p)[1]:
            assert p.poll() is None and time.monotonic() < end, (p.returncode, self.output(p))
            time.sleep(0.1)

    def output(self, p: subprocess.Popen[str]) -> tuple[str, str]:
        """(stdout, stderr) of agent ``p`` so far."""
        n = self.agents.index(p)
        return ((self.out.parent / f"agent{n}.out").read_text(), (self.out.parent / f"agent{n}.err").read_text())

    def wait(self, timeout: float = 180) -> tuple[int, str]:
        """The run's exit status and stderr (with the agents' stderr when it failed)."""
        self.run.wait(timeout=timeout)
        err = self.stderr.read_text()
        if self.run.returncode != 0:
            for p in self.agents:
                if p.poll() is None:
                    os.kill(p.pid, signal.SIGABRT)
                p.wait(timeout=10)
                err += f"\n--- agent pid {p.pid} (exit {p.returncode}): " + self.output(p)[1]
        return self.run.returncode, err

    def close(self) -> None:
        for p in [self.run, *self.agents]:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGTERM)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.kill(p.pid, signal.SIGKILL)
                    p.wait(timeout=10)
