"""The Python API is safe to call from a long-lived process (a notebook kernel, a script):
an interrupt stops a run's processes and is raised again, runs in a row leave nothing
behind, and the caller's own threads are left alone (docs/python.md).

The interrupt tests run their caller as a fresh Python (:func:`_interrupted_caller`,
:func:`_stubborn_caller`: its results as JSON on stdout), not in pytest's own process: a
SIGINT it sends itself that landed outside the expected window would end the whole pytest
session instead of failing one test, and a SIGINT disposition inherited from whoever
started pytest (ignored under ``nohup`` or a non-interactive shell's ``&``) would make the
test depend on how the suite was launched; the fresh caller pins Python's default
handler, as an interactive interpreter has it.  Processes are counted from ``/proc``.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

import diffmas
from diffmas.api import STOP_GRACE_S
from tests.helpers import PAPER, ROOT, SLACK_S, comparable, read_metrics, run_cli, wait_until

pytestmark = pytest.mark.integration

NINE = PAPER / "grouping-9x9-mobile.toml"
TWO = PAPER / "grouping-2x2-mobile.toml"
NINE_LONG = ("duration=20.0",)
"""Long enough that the 9x9 run cannot end before the interrupt."""
TWO_SHORT = ("duration=1.0",)
FORKED = 10
"""More descendants than this: the launcher is forking its nodes (81 agents, the plant, ...)."""
AGENTS = 81
RUNNING_S = 2.0
"""Wall seconds after the last node is forked: the run is stepping (a 20 s 9x9 takes ~12 s)."""
FORK_WAIT_S = 90.0
"""How long the 9x9's launcher may take to fork its nodes (2 shared cores)."""
GONE_WAIT_S = 2.0
"""How long after the re-raised interrupt every process of the run must be gone."""


# ----------------------------------------------------------------------------- /proc


def _procs(zombies: bool = True) -> dict[int, tuple[int, int, int, str]]:
    """Every process: pid → (ppid, session, start time in ticks, comm); zombies too unless
    not ``zombies`` (a zombie orphan is dead: its reaping is init's, not the caller's)."""
    out: dict[int, tuple[int, int, int, str]] = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except (FileNotFoundError, ProcessLookupError):
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        rest = stat[stat.rindex(")") + 2:].split()  # state ppid pgrp session ... starttime (field 22)
        if rest[0] == "Z" and not zombies:
            continue
        out[int(name)] = (int(rest[1]), int(rest[3]), int(rest[19]), comm)
    return out


def descendants(root: int | None = None) -> dict[int, tuple[int, str, int]]:
    """The processes whose parent chain reaches ``root`` (default this one): pid → (start
    time, comm, session)."""
    root = os.getpid() if root is None else root
    procs = _procs()
    kids: dict[int, list[int]] = {}
    for pid, (ppid, _sid, _start, _comm) in procs.items():
        kids.setdefault(ppid, []).append(pid)
    out: dict[int, tuple[int, str, int]] = {}
    todo = list(kids.get(root, []))
    while todo:
        pid = todo.pop()
        if pid not in out:
            _ppid, sid, start, comm = procs[pid]
            out[pid] = (start, comm, sid)
            todo += kids.get(pid, [])
    return out


def still_alive(seen: dict[int, tuple[int, str, int]]) -> list[int]:
    """The processes of ``seen`` still alive (the same pid and start time: not a reused pid;
    not a zombie)."""
    procs = _procs(zombies=False)
    return sorted(pid for pid, (start, _comm, _sid) in seen.items() if pid in procs and procs[pid][2] == start)


def in_sessions(sids: set[int]) -> list[int]:
    """Processes of the sessions ``sids``, wherever they were re-parented (an orphan's
    parent chain no longer reaches the caller; its session stays); zombies not counted."""
    return sorted(pid for pid, (_ppid, sid, _start, _comm) in _procs(zombies=False).items() if sid in sids)


# ----------------------------------------------------------------------------- 1. SIGINT


def _caller(name: str, *args: Any, timeout: float) -> dict[str, Any]:
    """Call this module's function ``name`` with ``args`` in a fresh Python in a session of
    its own; the JSON it prints last.  If it hangs, it and what it started are killed by pid."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    code = f"from tests.integration.test_api_safety import {name}; {name}(*{args!r})"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:  # it hung: end it and whatever it started, by pid
            for pid in [*descendants(proc.pid), proc.pid]:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            proc.wait()
    assert proc.returncode == 0, stderr
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    assert lines, (stdout, stderr)
    rep: dict[str, Any] = json.loads(lines[-1])
    print(json.dumps({k: v for k, v in rep.items() if k not in ("next", "seen_pids")}))
    return rep


def _interrupted_caller(phase: str) -> None:
    """A caller interrupted mid-run: a 9x9 run over processes in the main thread, a SIGINT
    to this process from a timer thread once the run's nodes exist (``phase`` "forking":
    more than :data:`FORKED` of them; "running": every node, :data:`RUNNING_S` later), then a
    2x2 run in the same process; what happened, as one JSON line on stdout."""
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as an interactive interpreter has it
    me = os.getpid()
    report: dict[str, Any] = {"pid": me}
    running = threading.Event()
    sent = threading.Event()
    t_sig = [0.0]
    seen: dict[int, tuple[int, str, int]] = {}

    def ready(now: dict[int, tuple[int, str, int]]) -> bool:
        if phase == "forking":
            return len(now) > FORKED
        comms = [comm for _start, comm, _sid in now.values()]
        return sum(c.startswith("dm-agent-") for c in comms) == AGENTS and "dm-recorder" in comms

    def interrupt() -> None:
        end = time.monotonic() + FORK_WAIT_S
        while running.is_set() and time.monotonic() < end:
            now = descendants(me)
            if ready(now):
                if phase == "running":
                    time.sleep(RUNNING_S)
                    now = descendants(me)
                seen.update(now)
                if running.is_set():  # the run has not ended (it cannot: 20 s of a 9x9)
                    t_sig[0] = time.monotonic()
                    sent.set()
                    os.kill(me, signal.SIGINT)
                return
            time.sleep(0.05)

    timer = threading.Timer(0.0, interrupt)
    t0 = time.monotonic()
    outcome = "returned"
    running.set()
    timer.start()
    try:
        diffmas.run(NINE, set=NINE_LONG)
    except KeyboardInterrupt:
        outcome = "KeyboardInterrupt"
    except BaseException as exc:  # reported, not raised: the test says what went wrong
        outcome = f"{type(exc).__name__}: {exc}"
    finally:
        t_end = time.monotonic()
        running.clear()
    timer.join(timeout=FORK_WAIT_S)
    report.update(outcome=outcome, sent=sent.is_set(), after_signal_s=t_end - t_sig[0] if sent.is_set() else None,
                  run_s=t_end - t0, seen=len(seen), seen_comms=sorted({c for _s, c, _sid in seen.values()}))
    # The run's own sessions (its launcher leads one): an orphaned node would stay in one.
    sessions = {sid for _start, _comm, sid in seen.values()} - {os.getsid(0)}
    t1 = time.monotonic()
    wait_until(lambda: not descendants(me) and not still_alive(seen) and not in_sessions(sessions), GONE_WAIT_S)
    report.update(gone_s=time.monotonic() - t1, left=sorted(descendants(me)), seen_alive=still_alive(seen),
                  in_session=in_sessions(sessions), sessions=sorted(sessions),
                  seen_pids={str(pid): start for pid, (start, _comm, _sid) in seen.items()})
    t2 = time.monotonic()
    try:
        report["next"] = diffmas.run(TWO, set=TWO_SHORT, record=False).metrics
    except BaseException as exc:
        report["next"] = f"{type(exc).__name__}: {exc}"
    report.update(next_s=time.monotonic() - t2, left_after_next=sorted(descendants(me)))
    print(json.dumps(report), flush=True)


@pytest.fixture(scope="module")
def cli_two(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The CLI's metrics for the short 2x2, unrecorded: what the API's runs must equal."""
    out = tmp_path_factory.mktemp("cli-2x2")
    r = run_cli("run", str(TWO), "--set", TWO_SHORT[0], "--set", "recorder.enabled=false", "--out", str(out),
                "--no-plots", "--quiet")
    assert r.returncode == 0, r.stderr
    return comparable(read_metrics(out), "agent_processes")


@pytest.mark.timeout(240)
@pytest.mark.parametrize("phase", ["forking", "running"])
def test_sigint_mid_run_stops_its_processes_and_the_next_run_works(cli_two, phase):
    before = descendants()
    rep = _caller("_interrupted_caller", phase, timeout=200)
    assert rep["sent"], f"the run's nodes never appeared: {rep}"
    assert rep["outcome"] == "KeyboardInterrupt", rep
    assert rep["seen"] > FORKED, rep
    # Mid-run the launcher stops its nodes in order and the interrupt is raised again well
    # within the grace.  While it forks, a Ctrl-C can be lost in the launcher (its
    # KeyboardInterrupt raised inside os.fork's at-fork hooks is printed and dropped):
    # the grace then runs out and what is left is killed.
    assert rep["after_signal_s"] < STOP_GRACE_S, rep  # forking too: the launcher holds an interrupt across its forks
    assert rep["left"] == [] and rep["seen_alive"] == [] and rep["in_session"] == [], rep
    assert isinstance(rep["next"], dict), rep["next"]
    assert comparable(rep["next"], "agent_processes") == cli_two
    assert rep["left_after_next"] == [], rep
    assert still_alive({int(pid): (start, "", 0) for pid, start in rep["seen_pids"].items()}) == []
    assert descendants() == before


# ----------------------------------------------------------------------------- a run that will not stop

STUBBORN_RUN = """
import os, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
kid = os.fork()
if kid == 0:  # a node in a process group of its own, as the launcher's nodes are
    os.setpgid(0, 0)
    time.sleep(60)
    os._exit(0)
with open(sys.argv[1] + ".tmp", "w") as f:
    f.write(f"{os.getpid()} {kid}")
os.replace(sys.argv[1] + ".tmp", sys.argv[1])
time.sleep(60)
"""
"""A run's process that ignores SIGINT and SIGTERM, with a child in another process group
that ignores them too (each ends by itself after 60 s at the latest); it writes both
pids to the file ``argv[1]``."""


def _stubborn_caller(interrupts: int, where: str) -> None:
    """The API's run process (:func:`diffmas.api._child`) running :data:`STUBBORN_RUN`,
    interrupted ``interrupts`` times (the second 1 s after the first, inside the grace);
    what happened, as one JSON line on stdout."""
    from diffmas.api import _child

    signal.signal(signal.SIGINT, signal.default_int_handler)
    me = os.getpid()
    pids = Path(where)
    sent: list[float] = []
    report: dict[str, Any] = {}
    seen: dict[int, tuple[int, str, int]] = {}

    def interrupt() -> None:
        if not wait_until(pids.exists, 30.0):
            return
        report["pids"] = [int(p) for p in pids.read_text().split()]
        procs = _procs()
        seen.update({pid: (procs[pid][2], procs[pid][3], procs[pid][1]) for pid in report["pids"] if pid in procs})
        for k in range(interrupts):
            if k:
                time.sleep(1.0)
            sent.append(time.monotonic())
            os.kill(me, signal.SIGINT)

    timer = threading.Timer(0.0, interrupt)
    timer.start()
    outcome = "returned"
    try:
        _child([sys.executable, "-c", STUBBORN_RUN, where], True)
    except KeyboardInterrupt:
        outcome = "KeyboardInterrupt"
    except BaseException as exc:
        outcome = f"{type(exc).__name__}: {exc}"
    t_end = time.monotonic()
    timer.join(timeout=60)
    t1 = time.monotonic()
    wait_until(lambda: not descendants(me) and not still_alive(seen), GONE_WAIT_S)
    report["gone_s"] = time.monotonic() - t1
    alive = still_alive(seen)
    report.update(outcome=outcome, after_s=[t_end - t for t in sent], alive=alive, left=sorted(descendants(me)),
                  seen_pids={str(pid): start for pid, (start, _comm, _sid) in seen.items()})
    print(json.dumps(report), flush=True)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("interrupts", [1, 2])
def test_an_interrupt_kills_a_run_that_will_not_stop_and_its_other_groups(tmp_path, interrupts):
    """A run's process that ignores SIGINT is SIGKILLed after STOP_GRACE_S, and with it every
    process of its session (a node in a process group of its own too); a second interrupt
    during the grace kills at once (and is raised)."""
    rep = _caller("_stubborn_caller", interrupts, str(tmp_path / "pids"), timeout=90)
    try:
        assert rep["outcome"] == "KeyboardInterrupt", rep
        assert len(rep["pids"]) == 2 and len(rep["after_s"]) == interrupts, rep
        if interrupts == 1:
            assert STOP_GRACE_S - SLACK_S < rep["after_s"][0] < STOP_GRACE_S + SLACK_S, rep
        else:
            assert rep["after_s"][1] < SLACK_S, rep
        assert rep["alive"] == [] and rep["left"] == [], rep
    finally:
        for pid in still_alive({int(pid): (start, "", 0) for pid, start in rep.get("seen_pids", {}).items()}):
            try:  # whatever the API left: ours to end
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


# ----------------------------------------------------------------------------- 2. runs in a row

IN_PROCESS_RUNS = 50
PROCESS_RUNS = 3


def _held() -> dict[str, Any]:
    """What this process holds: its open file descriptors (number → what it is), its
    threads, its descendants (pid → start time, comm, session); their counts."""
    gc.collect()
    fds = {}
    for fd in os.listdir("/proc/self/fd"):
        try:
            fds[int(fd)] = os.readlink(f"/proc/self/fd/{fd}")
        except FileNotFoundError:  # the listing's own descriptor, closed by now
            pass
    kids = descendants()
    threads = set(threading.enumerate())
    return {"fds": fds, "threads": threads, "descendants": kids,
            "counts": (len(os.listdir("/proc/self/fd")), threading.active_count(), len(kids))}


@pytest.mark.timeout(240)
def test_runs_in_a_row_leave_no_descriptor_thread_or_process_behind(cli_two):
    before = _held()  # no run first: even the first one in this process may leave nothing
    t0 = time.monotonic()
    for _ in range(IN_PROCESS_RUNS):
        res = diffmas.run(TWO, set=["duration=0.4"], inprocess=True)
        assert res.out is None and res.P_final > 0
    t_in = time.monotonic() - t0
    assert _held() == before
    t0 = time.monotonic()
    for _ in range(PROCESS_RUNS):
        res = diffmas.run(TWO, set=TWO_SHORT, record=False)
        assert comparable(res.metrics, "agent_processes") == cli_two
    t_proc = time.monotonic() - t0
    print(f"{IN_PROCESS_RUNS} in-process runs: {t_in:.2f} s; {PROCESS_RUNS} over processes: {t_proc:.2f} s; "
          f"held (fds, threads, descendants): {before['counts']}")
    assert _held() == before


# ----------------------------------------------------------------------------- 3. the caller's threads


@pytest.mark.timeout(120)
def test_the_callers_threads_carry_on_through_a_run_over_processes(cli_two):
    """Threads started before the call keep running through it (the caller is never
    forked, and nothing of it is stopped, signalled or re-handled), and are intact after."""
    stop = threading.Event()
    beats: list[float] = []
    local = threading.local()
    seen_local: list[object] = []
    errors: list[BaseException] = []
    forks: list[int] = []
    lock = threading.Lock()

    def ticker() -> None:
        local.mark = "ticker"
        while not stop.wait(0.01):
            beats.append(time.monotonic())
        seen_local.append(getattr(local, "mark", None))

    def holder() -> None:  # holds a lock of its own through the run
        with lock:
            stop.wait(60)

    def waiter() -> None:
        try:
            stop.wait(60)
        except BaseException as exc:  # nothing may be raised in it
            errors.append(exc)

    watching = [True]
    os.register_at_fork(before=lambda: forks.append(os.getpid()) if watching[0] else None)
    hooks = threading.excepthook
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD, signal.SIGPIPE)}
    threads = [threading.Thread(target=f, name=f"ours-{f.__name__}") for f in (ticker, holder, waiter)]
    threads.append(threading.Thread(target=waiter, name="ours-daemon", daemon=True))
    for t in threads:
        t.start()
    assert wait_until(lambda: len(beats) > 5 and lock.locked(), 10.0)
    try:
        t0 = time.monotonic()
        res = diffmas.run(TWO, set=TWO_SHORT, record=False)
        t1 = time.monotonic()
        assert comparable(res.metrics, "agent_processes") == cli_two
        assert all(t.is_alive() for t in threads), [t.name for t in threads if not t.is_alive()]
        during = [b for b in beats if t0 <= b <= t1]
        gaps = [b - a for a, b in zip(during, during[1:])]
        # It ticked on through the run: every 10 ms, never held up for long.
        assert len(during) > (t1 - t0) / 0.1 and max(gaps) < 1.0, (len(during), t1 - t0, max(gaps, default=None))
        assert lock.locked() and threading.excepthook is hooks and forks == []
        assert {sig: signal.getsignal(sig) for sig in handlers} == handlers
    finally:
        watching[0] = False
        stop.set()
        for t in threads:
            t.join(timeout=10)
    assert not any(t.is_alive() for t in threads)
    assert seen_local == ["ticker"] and errors == []
