"""The supervisor reaps exactly the children that ended, and with hundreds of children
running it looks at them one by one only once one of them has ended; children forked
inside ``held()`` start only once the block ends, and never if it fails or the parent dies."""

from __future__ import annotations

import os
import time

import pytest

from diffmas.runs.procs import Supervisor


def test_reap_reports_each_ended_child_once_and_polls_nothing_while_all_run(monkeypatch):
    sup, other = Supervisor(), Supervisor()
    r, w = os.pipe()

    def wait_for_pipe() -> int:
        os.close(w)
        os.read(r, 1)  # until the test closes its end
        return 0

    sleepers = [sup.spawn(f"sleeper-{i}", wait_for_pipe) for i in range(5)]
    os.close(r)
    try:
        calls: list[int] = []
        real = os.waitpid

        def counted(pid: int, options: int) -> tuple[int, int]:
            calls.append(pid)
            return real(pid, options)

        monkeypatch.setattr(os, "waitpid", counted)
        assert sup.reap() == [] and calls == []  # all running: no per-child look

        quick = sup.spawn("quick", lambda: 3)
        stranger = other.spawn("stranger", lambda: 0)  # another supervisor's child
        assert sup.wait(10.0, [quick])
        assert quick.status == 3 and calls  # now it looked, and found it
        assert sup.reap() == []  # reported once
        assert other.wait(10.0, [stranger]) and stranger.status == 0
        assert all(c.status is None for c in sleepers)
    finally:
        os.close(w)
    assert sup.wait(10.0)
    assert [c.status for c in sleepers] == [0] * 5 and sup.running() == []


def _started(r: int) -> list[tuple[int, float]]:
    """(pid, monotonic s) of every child that wrote "pid time" lines into the pipe ``r``."""
    with os.fdopen(r, "rb") as fh:
        return [(int(p), float(t)) for p, t in (line.split() for line in fh.read().splitlines())]


def _report_start(w: int) -> int:
    os.write(w, f"{os.getpid()} {time.monotonic()}\n".encode())
    return 0


def test_held_children_run_only_once_the_block_ends_and_the_others_at_once():
    sup = Supervisor()
    r, w = os.pipe()
    free = sup.spawn("free", lambda: _report_start(w))
    with sup.held():
        held = [sup.spawn(f"held-{i}", lambda: _report_start(w)) for i in range(4)]
        assert sup.wait(10.0, [free])  # a child spawned outside the block is not held
        time.sleep(0.3)  # long enough for an unheld child to have started
        released = time.monotonic()
    os.close(w)
    assert sup.wait(10.0) and [c.status for c in sup.children] == [0] * 5
    started = dict(_started(r))
    assert started.keys() == {c.pid for c in [free, *held]}
    assert started[free.pid] < released
    assert all(started[c.pid] >= released for c in held)


def test_held_children_exit_without_running_when_the_block_fails():
    sup = Supervisor()
    r, w = os.pipe()
    held: list = []
    with pytest.raises(RuntimeError), sup.held():
        held += [sup.spawn(f"held-{i}", lambda: _report_start(w)) for i in range(3)]
        raise RuntimeError("a fork failed")
    os.close(w)
    assert sup.wait(10.0) and [c.status for c in held] == [1] * 3
    assert _started(r) == []


def test_held_children_exit_without_running_when_their_parent_dies():
    """The parent dies inside held(): its held children see end of file and exit (the
    parent-death signal would end them too), never running their target."""
    sup = Supervisor()
    r, w = os.pipe()
    pids_r, pids_w = os.pipe()

    def parent() -> int:
        inner = Supervisor()
        with inner.held():
            for i in range(3):
                os.write(pids_w, f"{inner.spawn(f'held-{i}', lambda: _report_start(w)).pid}\n".encode())
            os._exit(0)  # dies holding them
        return 1

    mid = sup.spawn("parent", parent)
    os.close(pids_w)
    assert sup.wait(10.0, [mid]) and mid.status == 0
    os.close(w)
    with os.fdopen(pids_r, "rb") as fh:
        pids = [int(p) for p in fh.read().split()]
    assert len(pids) == 3
    deadline = time.monotonic() + 10.0
    while any(os.path.exists(f"/proc/{p}") and "Z" not in _state(p) for p in pids):
        assert time.monotonic() < deadline, "a held child outlived its parent"
        time.sleep(0.01)
    assert _started(r) == []


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"
