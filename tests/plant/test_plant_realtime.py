"""Realtime mode against the test's own clock: the plant node is polled with wall times the
test chooses, its agents answer over the in-memory bus, and the test checks what it
publishes against the times it was given.

- never ahead: after every poll at wall time w, the latest simulated time published is
  at most rate × (w − w0) (w0: the first poll after the start, where the node's clock
  starts) and never behind it by a plant step or more (it catches up at once);
- a tick of simulated time t is published no earlier than w0 + t / rate;
- late ticks and late commands are what the test counts from its own clock.
"""

from __future__ import annotations

import dataclasses

import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Done, Status, Tick
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.runs.assembly import assemble
from diffmas.scenario.root import load_scenario
from tests.handshake import join
from tests.helpers import PAPER


def _run(rate: float, walls: list[float]) -> tuple[dict, float]:
    """Poll a realtime 2x2 run (2 s) at the wall times ``walls`` (running the bus after
    each); return what the test saw and the run's control period (s of simulated time)."""
    s = load_scenario(PAPER / "grouping-2x2-mobile.toml", ["duration=2.0"])
    a = dataclasses.replace(assemble(s), realtime=True, rate=rate)
    keys, hub = Keys("rt"), MemoryHub()
    plant = a.plant_node(MemoryBus(hub), keys, expect={f"agent/{i}" for i in range(a.n_agents)})
    agents = [a.agent_node(MemoryBus(hub), keys, i) for i in range(a.n_agents)]
    seen: dict = {"ticks": [], "status_t": [], "done": None, "after_poll": []}
    obs = join(hub, keys, range(a.n_agents))
    poll_now = [0.0]
    obs.subscribe(keys.tick, lambda k, p: seen["ticks"].append((codec.decode(Tick, p).t, poll_now[0])))
    obs.subscribe(keys.status, lambda k, p: seen["status_t"].extend(codec.decode(Status, p).t))
    obs.subscribe(keys.done, lambda k, p: seen.__setitem__("done", codec.decode(Done, p)))
    hub.run()
    assert agents and not seen["ticks"]
    for w in walls:
        poll_now[0] = w
        plant.poll(w)
        hub.run()
        seen["after_poll"].append((w, max(seen["status_t"], default=0.0)))
    return seen, s.agents.control_period


def _walls(rate: float, step: float, jumps: dict[int, float] | None = None) -> list[float]:
    """Wall times from 100.0 every ``step`` s (plus ``jumps[k]`` s after poll k) until the run is surely over."""
    out, w, k = [], 100.0, 0
    while w < 100.0 + 2.0 / rate + 1.0:
        out.append(w)
        w += step + (jumps or {}).get(k, 0.0)
        k += 1
    return out


@pytest.mark.parametrize("rate", [1.0, 4.0])
def test_never_ahead_of_the_wall_clock_and_caught_up_after_every_poll(rate):
    dt = 0.002
    walls = _walls(rate, 0.013 / rate)  # not a multiple of a plant step
    seen, period = _run(rate, walls)
    w0 = walls[0]
    for w, t in seen["after_poll"]:
        due = min(2.0, rate * (w - w0))
        assert t <= due + 1e-9, (w - w0, t, due)          # never ahead
        assert t > due - dt - 1e-9, (w - w0, t, due)       # behind by less than one plant step
    assert seen["status_t"][-1] == pytest.approx(2.0) and len(seen["status_t"]) == 1001
    ticks = seen["ticks"]
    assert [round(t, 9) for t, _ in ticks] == [round(0.4 + k * period, 9) for k in range(8)]
    for t, w in ticks:
        assert w - w0 >= t / rate - 1e-9, (t, w - w0)   # published no earlier than its time
    done = seen["done"]
    assert done is not None and done.late_ticks == 0 and done.late_commands == 0


def test_late_ticks_and_commands_are_what_the_test_clock_says():
    """The wall clock jumps by 2.5 control periods twice: the plant catches up through
    the backlog, publishing every tick in turn, and counts as late exactly the ticks
    published more than one period (of wall time) after they were due and the commands
    that answered a tick after the next one had been published."""
    rate = 2.0
    period_wall = 0.2 / rate
    walls = _walls(rate, 0.01, jumps={20: 2.5 * period_wall, 60: 2.5 * period_wall})
    seen, _ = _run(rate, walls)
    w0 = walls[0]
    ticks = seen["ticks"]
    assert len(ticks) == 8
    late = sum(1 for t, w in ticks if (w - w0) - t / rate > period_wall + 1e-9)
    by_poll: dict[float, int] = {}
    for _, w in ticks:
        by_poll[w] = by_poll.get(w, 0) + 1
    # every agent answers every tick; its answer to all but the last tick of a burst
    # arrives after the next tick was published
    late_cmds = 4 * sum(n - 1 for n in by_poll.values())
    assert late > 0 and late_cmds > 0, (late, by_poll)
    done = seen["done"]
    assert done is not None
    assert (done.late_ticks, done.late_commands) == (late, late_cmds)
    assert seen["status_t"][-1] == pytest.approx(2.0) and len(seen["status_t"]) == 1001  # no step skipped
