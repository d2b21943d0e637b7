"""Child processes of a run: forked from the warm launcher, supervised, reaped.

Children are forked (docs/architecture.md, Processes): the parent has imported numpy, scipy and zenoh but
opened no Zenoh session, so each child starts in milliseconds and opens its own.
All children share one new process group (not the terminal's, so a Ctrl-C reaches
only the launcher, which then shuts them down in order), and each asks the kernel
to send it SIGTERM if the launcher dies, so no child outlives its launcher.
Shutdown escalates SIGINT → SIGTERM → SIGKILL with logged timeouts, as ros2 launch's
``execute_local`` does.

Children forked inside :meth:`Supervisor.held` wait before running their body until the
block ends: on 2 cores the scheduler shares a core equally among runnable processes, so
hundreds of children already opening their sessions would otherwise take most of the CPU
from the one loop still forking the rest, and the last of them would start late.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

_PR_SET_PDEATHSIG = 1


def _load_prctl() -> Callable[..., int] | None:
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError, TypeError):  # not Linux (TypeError: no CDLL(None) on Windows)
        return None


_PRCTL = _load_prctl()
"""Loaded once, here: loading it in each child costs that child CPU and page faults."""


def _die_with_parent() -> None:
    if _PRCTL is not None:  # else not Linux: orphans are reaped by the supervisor only
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def _some_child_exited() -> bool:
    """Whether a child of this process (any supervisor's) has ended and awaits reaping;
    reaps nothing.  True when that cannot be told, so the caller then looks at each."""
    try:
        return os.waitid(os.P_ALL, 0, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:  # no children at all: each Child is then marked gone
        return True
    except (AttributeError, OSError):  # no waitid on this platform
        return True


@dataclass
class Child:
    name: str
    pid: int
    status: int | None = None
    """Exit status once reaped (negative: killed by that signal)."""
    planned_kill: bool = False
    """Killed on purpose (``[faults] kill``): its death is part of the run."""


_PR_SET_NAME = 15


def _set_name(name: str) -> None:
    """Name the process for ps/top and /proc/PID/comm ("dm-agent-3"; 15 bytes at most),
    so a user — or a test — can tell forked children apart."""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_NAME, ctypes.c_char_p(f"dm-{name}".encode()[:15]), 0, 0, 0)


class Supervisor:
    """Forks and reaps the processes of one run."""

    def __init__(self, log: Callable[[str], None] | None = None) -> None:
        self.children: list[Child] = []
        self.pgid: int | None = None
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self._gate: tuple[int, int] | None = None
        """The pipe (read end, write end) held children wait on, inside :meth:`held`."""
        self._held = 0
        """How many children :meth:`held` holds."""

    @contextmanager
    def held(self) -> Iterator[None]:
        """Children spawned inside the block run their target only once the block ends,
        all together; if it ends by an exception, or this process dies first, they exit
        with status 1 without running it.

        A held child waits in a blocking read of a pipe, costing no CPU, with its signals
        already the default ones. Leaving the block writes one byte per held child; each
        child reads one, and reads end of file instead once every write end is closed
        (each child closes its copy at once), which is how a child tells that the block
        failed or its parent is gone."""
        assert self._gate is None, "held() does not nest"
        r, w = os.pipe()
        self._gate = (r, w)
        self._held = 0
        try:
            yield
            go = b"g" * self._held
            while go:
                go = go[os.write(w, go):]  # past the pipe's capacity it waits for readers
        finally:
            self._gate = None
            os.close(w)
            os.close(r)

    def spawn(self, name: str, target: Callable[[], int]) -> Child:
        """Fork a child that runs ``target()`` and exits with its return value."""
        parent = os.getpid()
        # An interrupt that lands inside os.fork() is raised in its after-fork hooks, where
        # Python prints and drops it: the run would go on. Blocked across the fork, it stays
        # pending and is raised as the parent unblocks it, with the child already known.
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            pid = os.fork()
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            raise
        if pid == 0:  # child
            code = 1
            try:
                os.setpgid(0, self.pgid or 0)
                _die_with_parent()
                _set_name(name)
                if os.getppid() != parent:  # the launcher died before prctl took effect
                    os._exit(1)
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
                if self._gate is not None:
                    r, w = self._gate
                    os.close(w)
                    if os.read(r, 1) != b"g":  # end of file: held() failed, or the parent is gone
                        os._exit(1)
                    os.close(r)
                code = int(target() or 0)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except BaseException:  # a child must never return into the launcher's code
                traceback.print_exc()
                code = 1
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        try:
            os.setpgid(pid, self.pgid or pid)  # also in the parent, to avoid a race
        except (PermissionError, ProcessLookupError):
            pass
        if self.pgid is None:
            self.pgid = pid
        if self._gate is not None:
            self._held += 1
        child = Child(name, pid)
        self.children.append(child)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        return child

    def reap(self) -> list[Child]:
        """Collect children that have exited; return the newly ended ones."""
        if not _some_child_exited():  # one system call, not one per child (hundreds in a run)
            return []
        ended = []
        for c in self.children:
            if c.status is not None:
                continue
            try:
                pid, raw = os.waitpid(c.pid, os.WNOHANG)
            except ChildProcessError:
                c.status = -1
                ended.append(c)
                continue
            if pid:
                c.status = os.waitstatus_to_exitcode(raw)
                ended.append(c)
        return ended

    def running(self) -> list[Child]:
        self.reap()
        return [c for c in self.children if c.status is None]

    def wait(self, timeout: float, children: list[Child] | None = None) -> bool:
        """Wait up to ``timeout`` s for ``children`` (default all) to exit."""
        end = time.monotonic() + timeout
        group = children if children is not None else self.children
        while True:
            self.reap()
            if all(c.status is not None for c in group):
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(0.005)

    def signal_all(self, sig: int, children: list[Child] | None = None) -> None:
        for c in children if children is not None else self.children:
            if c.status is None:
                try:
                    os.kill(c.pid, sig)
                except ProcessLookupError:
                    pass

    ESCALATION = ((signal.SIGINT, 2.0), (signal.SIGTERM, 2.0), (signal.SIGKILL, 5.0))
    """Signals sent in turn, each with how long (s) to wait for the children to exit."""
    ABORT = ((signal.SIGINT, 1.5), (signal.SIGTERM, 1.0), (signal.SIGKILL, 1.0))
    """The same on an abort (Ctrl-C, a failure): the launcher must be gone within 5 s."""

    def shutdown(self, grace: float = 3.0, children: list[Child] | None = None,
                 escalation: tuple[tuple[int, float], ...] = ESCALATION) -> None:
        """Ensure ``children`` (default all) have exited: wait, then SIGINT → SIGTERM → SIGKILL."""
        group = children if children is not None else self.children
        if self.wait(grace, group):
            return
        for sig, timeout in escalation:
            alive = [c for c in group if c.status is None]
            self.log(f"diffmas: {len(alive)} process(es) still running ({', '.join(c.name for c in alive[:5])}"
                     f"{'...' if len(alive) > 5 else ''}); sending {signal.Signals(sig).name}")
            self.signal_all(sig, group)
            if self.wait(timeout, group):
                return
        self.log("diffmas: processes survived SIGKILL: " + ", ".join(str(c.pid) for c in group if c.status is None))
