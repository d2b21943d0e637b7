"""The supervisor reaps exactly the children that ended, and with hundreds of children
running it looks at them one by one only once one of them has ended."""

from __future__ import annotations

import os

from diffmas.procs import Supervisor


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
