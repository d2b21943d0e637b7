"""The keyed beacon transport in-process: the same run as the plant's medium, and what it delivers.

``comm.beacons = "keyed"``: robots publish beacons on ``beacon/<cx>/<cy>/<id>`` and
subscribe to the cells within their range; the medium still decides who hears what, so
every P(t) sample and trajectory equals the plant-medium run's, under every channel model
and fault, while the beacons delivered per robot follow its neighbourhood.
"""

from __future__ import annotations

import msgspec
import pytest

from diffmas.report.metrics import comm_metrics
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import ROOT

COMM = ROOT / "scenarios" / "comm"


def _pair(path, *sets):
    out = {}
    for transport in ("plant", "keyed"):
        s = load_scenario(path, [f"comm.beacons='{transport}'", *sets])
        out[transport] = (run_inprocess(assemble(s)), s)
    return out


@pytest.mark.parametrize("path,sets", [
    (COMM / "range-9x9.toml", ("duration=2.0", "comm.range=0.3", "comm.latency=0.25", "comm.jitter=0.2",
                                "comm.loss.model='bernoulli'", "comm.loss.p=0.3")),
    (COMM / "bursty-4x4.toml", ()),
    (COMM / "blackout-4x4.toml", ()),
    (COMM / "lossy-4x4.toml", ("comm.links=[{sender=1, receiver=2, loss={model='bernoulli', p=1.0}}, "
                               "{receiver=3, latency=0.4, jitter=0.1}]",)),
    (ROOT / "scenarios" / "paper" / "grouping-4x4-mobile.toml", ()),
], ids=["range-latency-loss", "bursty", "blackout", "per-link", "broadcast"])
def test_keyed_equals_the_plant_medium(path, sets):
    runs = _pair(path, *sets)
    (p, _), (k, sk) = runs["plant"], runs["keyed"]
    assert k.P == p.P and k.t == p.t and k.positions == p.positions
    assert k.done.comm.heard == p.done.comm.heard and k.done.dropped == p.done.dropped
    assert k.done.comm.missing == 0
    # Beacons really travelled over the bus: at least every one that was heard.
    assert sum(k.done.comm.received.values()) >= sum(k.done.comm.heard.values()) > 0
    assert p.done.comm.received == {}
    m = comm_metrics(k.done, msgspec.to_builtins(sk))
    assert m["beacons"] == "keyed" and m["keyed"]["missing"] == 0


def test_a_killed_robot_is_not_waited_for():
    # Robot 5 dies as tick 8 begins: over the keyed transport the beacon it would have sent
    # then never comes (in the plant's medium its radio still sends it), and nobody waits.
    runs = _pair(COMM / "kill-4x4.toml")
    (p, _), (k, _) = runs["plant"], runs["keyed"]
    assert k.done.dropped == p.done.dropped == {"5": 8}
    assert k.done.comm.missing == 0 and len(k.P) == len(p.P)
    heard_p, heard_k = p.done.comm.heard, k.done.comm.heard
    assert sum(heard_p.values()) - sum(heard_k.values()) == 15  # the 15 others, once each
    assert abs(k.P[-1] - p.P[-1]) < 1e-3 * p.P[-1]


def test_deliveries_follow_the_neighbourhood_not_the_swarm():
    # Fixed range 0.2 in Ω: from 16 to 100 robots, what Zenoh delivers per robot per tick
    # stays within a small factor of what it hears (its neighbours), and a shrinking
    # share of the swarm.
    rows = []
    for g in (4, 7, 10):
        s = load_scenario(COMM / "range-9x9.toml", ["comm.beacons='keyed'", f"agents.grid={g}", "comm.range=0.2",
                                                   "duration=1.4", "agents.start_time=0.2"])
        r = run_inprocess(assemble(s))
        m = comm_metrics(r.done, msgspec.to_builtins(s))
        per_tick = m["keyed"]["received_per_agent_tick"]
        heard = m["heard_total"] / m["agent_ticks"]
        rows.append((g * g, per_tick, heard))
        assert heard <= per_tick <= 2.5 * heard
    shares = [per_tick / (n - 1) for n, per_tick, _ in rows]
    assert shares[0] > shares[1] > shares[2] and shares[2] < 0.35
