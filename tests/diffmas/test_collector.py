"""The run result's snapshot: what the launcher hands the plots while handlers still fill the result."""

from __future__ import annotations

from diffmas.bus.messages import Rejected
from diffmas.runs.collector import RunResult


def test_a_snapshot_keeps_what_was_there_while_the_result_goes_on_filling():
    r = RunResult(t=[0.0, 0.1], P=[1.0, 0.9], traj_t=[0.0], positions=[((0.1, 0.2),)], tick=3,
                  rejected_by_kind={"status": 1})
    snap = r.snapshot()
    r.t.append(0.2)
    r.rejected_by_kind["done"] = 2
    r.reports["agent/0"] = Rejected(node="agent/0", total=0)
    r.tick = 4
    assert snap.t == [0.0, 0.1] and snap.P == [1.0, 0.9] and snap.positions == [((0.1, 0.2),)]
    assert snap.rejected_by_kind == {"status": 1} and snap.reports == {} and snap.tick == 3
