"""A `diffmas run` watched from outside: its phase lines, its child processes, its exit.

For the shutdown and robustness tests: every wait is bounded, children are found through
``/proc`` (the launcher's own children, named ``dm-<node>`` by it), and the run is
killed by its pid if a test leaves it running.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

from tests.helpers import ROOT


def children(pid: int) -> dict[int, str]:
    """The live children of ``pid``: pid → name (``/proc/PID/comm``, e.g. ``dm-agent-3``)."""
    out: dict[int, str] = {}
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except FileNotFoundError:
        return out
    for task in tasks:
        try:
            kids = (task / "children").read_text().split()
        except FileNotFoundError:
            continue
        for k in kids:
            try:
                out[int(k)] = Path(f"/proc/{k}/comm").read_text().strip()
            except FileNotFoundError:
                pass
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


class LineReader:
    """The lines of a child's pipe, read on a daemon thread: every wait for one is bounded.

    :attr:`queue` gets each line as it is read, then None once the pipe closes.
    """

    def __init__(self, pipe: IO[str]) -> None:
        self.queue: queue.Queue[str | None] = queue.Queue()
        self._pipe = pipe
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self._pipe:
            self.queue.put(line)
        self.queue.put(None)

    def line(self, timeout: float) -> str:
        """The next line, waited for at most ``timeout`` s; fail if none comes or the pipe closes."""
        try:
            line = self.queue.get(timeout=timeout)
        except queue.Empty:
            raise AssertionError(f"no line within {timeout} s") from None
        assert line is not None, "the pipe closed before a line came"
        return line

    def rest(self, timeout: float) -> str:
        """Every line until the pipe closes, waited for at most ``timeout`` s in all."""
        end = time.monotonic() + timeout
        out: list[str] = []
        while True:
            try:
                line = self.queue.get(timeout=max(0.0, end - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"the pipe did not close within {timeout} s: {''.join(out)}") from None
            if line is None:
                return "".join(out)
            out.append(line)


def wait_gone(pids: list[int], timeout: float = 5.0) -> list[int]:
    """Wait up to ``timeout`` s for ``pids`` to end; return those still alive."""
    end = time.monotonic() + timeout
    while any(alive(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.02)
    return [p for p in pids if alive(p)]


class RunWatch:
    """``python -m diffmas ARGS`` with its stderr read line by line on a thread."""

    def __init__(self, *args: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen([sys.executable, "-m", "diffmas", *args], env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        assert self.proc.stderr is not None
        self._q = LineReader(self.proc.stderr).queue
        self.seen: dict[int, str] = {}
        """Every child seen so far (pid → name)."""

    def wait_line(self, text: str, timeout: float = 90.0) -> str:
        """Block (bounded) until a stderr line contains ``text``; fail if the run ends first."""
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            assert left > 0, f"no line with {text!r} within {timeout} s:\n{self.stderr()}"
            try:
                line = self._q.get(timeout=min(left, 0.5))
            except queue.Empty:
                self.kids()
                continue
            assert line is not None, f"the run ended before {text!r}:\n{self.stderr()}"
            self.lines.append(line)
            self.kids()
            if text in line:
                return line

    def kids(self) -> dict[int, str]:
        now = children(self.proc.pid)
        self.seen.update(now)
        return now

    def kid(self, name: str) -> int:
        """The pid of the child named ``dm-<name>``."""
        found = [p for p, n in self.kids().items() if n == f"dm-{name}"[:15]]
        assert len(found) == 1, f"child dm-{name}: {self.kids()}"
        return found[0]

    def signal(self, sig: int) -> float:
        assert self.proc.poll() is None, f"the run already ended:\n{self.stderr()}"
        self.kids()
        self.proc.send_signal(sig)
        return time.monotonic()

    def wait(self, timeout: float) -> int:
        self.proc.wait(timeout=timeout)
        return self.proc.returncode

    def stderr(self) -> str:
        while True:
            try:
                line = self._q.get_nowait()
            except queue.Empty:
                break
            if line is not None:
                self.lines.append(line)
        return "".join(self.lines)

    def finish(self, timeout: float = 10.0) -> str:
        """Wait (bounded) for stderr to close; return all of it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self._q.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            if line is None:
                break
            self.lines.append(line)
        return "".join(self.lines)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)
        wait_gone(list(self.seen), 5.0)
