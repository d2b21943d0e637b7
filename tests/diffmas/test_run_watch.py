"""The launcher's console view of the robots over the in-memory bus: a line per drop and
per robot's first refused command, why a robot is not ready, and the run's last line."""

from __future__ import annotations

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Done, Notice, Welcome
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.runs.watch import RobotWatch, outcome_line


def _done(**kw: object) -> Done:
    base: dict = {"ticks": 10, "t": 2.0, "samples": 11, "rejected": 0, "dropped": {}}
    return Done(**(base | kw))


def test_each_drop_and_the_first_refusal_of_a_robot_are_said_once():
    keys, hub, lines = Keys("w"), MemoryHub(), []
    watch = RobotWatch(MemoryBus(hub), keys, lines.append)
    bus = MemoryBus(hub)
    for tick, kind, why in ((3, "refused", "its t 0.7 s is not tick 3's time 0.8 s"), (4, "refused", "again"),
                            (5, "dropped", "barrier timeout"), (6, "dropped", "barrier timeout")):
        bus.publish(keys.notice(1), codec.encode(Notice(agent=1, tick=tick, t=0.4 + 0.2 * tick, kind=kind, reason=why)))
    bus.publish(keys.notice(2), b"junk")
    hub.run()
    assert lines == ["diffmas run: robot 1: a command was refused at tick 3 (t = 1.000 s): its t 0.7 s is not tick "
                     "3's time 0.8 s", "diffmas run: robot 1 dropped at tick 5 (t = 1.400 s): barrier timeout"]
    assert set(watch.dropped) == {1}


def test_why_a_robot_is_not_ready():
    keys, hub = Keys("w"), MemoryHub()
    watch = RobotWatch(MemoryBus(hub), keys, lambda line: None)
    bus = MemoryBus(hub)
    bus.publish(keys.welcome(0), codec.encode(Welcome(agent=0, protocol=2, accepted=False, reason="declared ready "
                                                                                                "without a Hello")))
    bus.publish(keys.welcome(1), codec.encode(Welcome(agent=1, protocol=2, accepted=True)))
    hub.run()
    assert watch.why_not_ready(0, token_up=True) == "refused: declared ready without a Hello"
    assert watch.why_not_ready(1, token_up=False) == "welcomed, but its ready token never came"
    assert watch.why_not_ready(2, token_up=True) == "its ready token is up but the plant heard no Hello"
    assert watch.why_not_ready(3, token_up=False) == "its agent never said Hello"
    bus.publish(keys.welcome(0), codec.encode(Welcome(agent=0, protocol=2, accepted=True)))
    hub.run()
    assert 0 in watch.accepted and 0 not in watch.refused


def test_the_last_line_says_how_the_run_ended():
    assert outcome_line(_done()) == "diffmas run: done"
    dropped = _done(dropped={"3": 12, "10": 2}, dropped_why={"3": "barrier timeout", "10": "lost liveliness"})
    assert outcome_line(dropped) == ("diffmas run: done with faults: robot 3 dropped at tick 12 (barrier timeout); "
                                     "robot 10 dropped at tick 2 (lost liveliness)")
    fault = _done(reason="fault: robot 2, tick 2 (t = 0.8 s): raised ZeroDivisionError")
    assert outcome_line(fault) == ("diffmas run: failed: a controller fault stopped the run at t = 2 s: robot 2, "
                                   "tick 2 (t = 0.8 s): raised ZeroDivisionError")
    assert outcome_line(None, error="timed out") == "diffmas run: failed: timed out"
    assert outcome_line(None, interrupted=True) == "diffmas run: interrupted"
    assert "done" not in outcome_line(fault).split(":")[1]
