"""plant.radio: the medium — who hears whom, per-link accounting, loss, latency, range,
blackouts — deterministic from the seed."""

from __future__ import annotations

import numpy as np
import pytest

from diffmas.plant.radio import Radio, link_summary
from diffmas.world.radio_channel import Blackout, ChannelConfig, Link, LinkOverride, Loss

PERIOD = 0.2


def grid(n: int) -> np.ndarray:
    return np.array([((a + 1) / (n + 1), (b + 1) / (n + 1)) for a in range(n) for b in range(n)])


def run(cfg: ChannelConfig, pos: np.ndarray, ticks: int, live=None):
    radio = Radio(cfg, len(pos), PERIOD)
    airs = [radio.step(k, 0.4 + k * PERIOD, pos, live if live is not None else range(len(pos))) for k in range(ticks)]
    return radio, airs


def check_invariant(radio: Radio) -> None:
    t = radio.totals
    assert int(t.offered.sum()) == int(t.delivered.sum()) + int(t.dropped.sum()) + radio.in_flight


def test_broadcast_everyone_hears_everyone_at_the_tick():
    pos = grid(4)
    radio, airs = run(ChannelConfig(seed=1), pos, 3)
    for k, air in enumerate(airs):
        assert air.transmitted == 16 and air.offered == air.delivered == 16 * 15 and air.dropped == 0
        for r in range(16):
            senders, seqs = air.heard_by(r)
            assert senders.tolist() == [s for s in range(16) if s != r]
            assert (seqs == k).all()
    t, p = radio.stamp(2)
    assert t == pytest.approx(0.8) and np.array_equal(p, pos)
    check_invariant(radio)


def test_dead_robots_neither_send_nor_hear():
    pos = grid(3)
    _, airs = run(ChannelConfig(seed=1), pos, 1, live=[0, 1, 2, 4])
    air = airs[0]
    assert air.transmitted == 4 and air.delivered == 4 * 3
    assert air.heard_by(3)[0].size == 0
    assert air.heard_by(0)[0].tolist() == [1, 2, 4]


def test_range_limits_who_hears():
    pos = grid(9)  # spacing 0.1
    radio, airs = run(ChannelConfig(seed=1, range=0.15), pos, 1)
    air = airs[0]
    # 4-neighbours (0.1) and diagonals (0.141) only
    centre = 4 * 9 + 4
    assert sorted(air.heard_by(centre)[0].tolist()) == sorted(
        [centre + d for d in (-10, -9, -8, -1, 1, 8, 9, 10)])
    corner = 0
    assert sorted(air.heard_by(corner)[0].tolist()) == [1, 9, 10]
    assert air.offered == air.delivered < 81 * 80 * 0.15
    d = np.hypot(*(pos[radio.senders] - pos[radio.receivers]).T)
    assert air.offered == int((d <= 0.15).sum())


def test_bernoulli_drop_ratio_is_measured():
    cfg = ChannelConfig(seed=3, default=Link(Loss("bernoulli", p=0.3)))
    radio, airs = run(cfg, grid(9), 23)
    t = radio.totals
    ratio = t.dropped.sum() / (t.delivered.sum() + t.dropped.sum())
    assert ratio == pytest.approx(0.3, abs=0.01)
    assert sum(a.delivered for a in airs) == t.delivered.sum()
    check_invariant(radio)


def test_same_seed_same_air_other_seed_other_air():
    cfg = ChannelConfig(seed=3, default=Link(Loss("gilbert-elliott", p_gb=0.2, p_bg=0.4), latency=0.1, jitter=0.4))
    _, a = run(cfg, grid(4), 10)
    _, b = run(cfg, grid(4), 10)
    _, c = run(ChannelConfig(seed=4, default=cfg.default), grid(4), 10)
    for x, y in zip(a, b):
        assert np.array_equal(x.receiver, y.receiver) and np.array_equal(x.sender, y.sender)
        assert np.array_equal(x.seq, y.seq)
    assert any(not np.array_equal(x.sender, z.sender) for x, z in zip(a, c))


def test_a_links_fate_does_not_depend_on_the_swarm_size():
    cfg = ChannelConfig(seed=8, default=Link(Loss("bernoulli", p=0.5)))
    pos = np.random.default_rng(1).random((7, 2))
    _, small = run(cfg, pos[:4], 12)
    _, big = run(cfg, pos, 12)
    for x, y in zip(small, big):
        keep = (y.sender < 4) & (y.receiver < 4)
        assert np.array_equal(x.sender, y.sender[keep]) and np.array_equal(x.receiver, y.receiver[keep])


def test_latency_delivers_at_a_later_tick():
    cfg = ChannelConfig(seed=1, default=Link(latency=0.3))  # 1.5 periods: two ticks later
    radio, airs = run(cfg, grid(2), 5)
    assert airs[0].delivered == airs[1].delivered == 0
    for k in (2, 3, 4):
        assert airs[k].delivered == 12 and (airs[k].seq == k - 2).all()
    assert radio.in_flight == 2 * 12
    check_invariant(radio)
    # the stamps of what arrives stay readable for the tick it arrives at
    for _s, q in zip(airs[4].sender.tolist(), airs[4].seq.tolist()):
        t, pos = radio.stamp(q)
        assert t == pytest.approx(0.4 + q * PERIOD)


def test_jitter_spreads_arrivals_and_loses_nothing():
    cfg = ChannelConfig(seed=5, default=Link(latency=0.0, jitter=0.6))
    radio, airs = run(cfg, grid(3), 30)
    ages = np.concatenate([k - a.seq for k, a in enumerate(airs)])
    assert set(ages.tolist()) == {1, 2, 3}  # any positive delay misses the tick it was sent at
    assert radio.totals.dropped.sum() == 0
    check_invariant(radio)


def test_link_override_cuts_one_link():
    cfg = ChannelConfig(seed=1, overrides=(LinkOverride(sender=0, receiver=1, loss=Loss("bernoulli", p=1.0)),))
    radio, airs = run(cfg, grid(2), 4)
    for air in airs:
        assert 0 not in air.heard_by(1)[0].tolist()
        assert 1 in air.heard_by(0)[0].tolist()
    k = radio.link_index(0, 1)
    assert radio.totals.dropped[k] == 4 and radio.totals.dropped.sum() == 4
    assert radio.senders[k] == 0 and radio.receivers[k] == 1


def test_blackout_silences_a_radio_both_ways():
    cfg = ChannelConfig(seed=1, blackouts=(Blackout(agent=2, start=0.6, end=1.0),))
    radio, airs = run(cfg, grid(2), 5)  # ticks at 0.4, 0.6, 0.8, 1.0, 1.2
    for k, air in enumerate(airs):
        dark = k in (1, 2)
        assert air.transmitting[2] == (not dark)
        assert (2 in air.sender.tolist()) == (not dark)
        assert (air.heard_by(2)[0].size == 0) == dark
        assert air.dropped == (3 if dark else 0)  # offered to 2, which cannot hear
    assert radio.totals.transmitted.tolist() == [5, 5, 3, 5]


def test_beacon_in_flight_to_a_receiver_that_goes_dark_is_dropped():
    cfg = ChannelConfig(seed=1, default=Link(latency=0.2), blackouts=(Blackout(agent=0, start=0.6, end=0.7),))
    radio, airs = run(cfg, grid(2), 3)
    assert airs[1].dropped == 3  # the tick-0 beacons to 0 arrive while it is dark
    assert airs[1].delivered == 9  # ... the other tick-0 beacons (0's own included) arrive
    assert airs[2].delivered == 9  # 0 did not transmit at tick 1
    check_invariant(radio)


def test_link_summary_lists_active_links_only():
    cfg = ChannelConfig(seed=1, range=0.5)
    radio, airs = run(cfg, np.array([[0.1, 0.1], [0.2, 0.1], [0.9, 0.9]]), 1)
    summary = link_summary(airs[0], radio.senders, radio.receivers)
    assert summary == {"src": [0, 1], "dst": [1, 0], "offered": [1, 1], "delivered": [1, 1], "dropped": [0, 0]}


def test_ticks_must_increase():
    radio = Radio(ChannelConfig(), 2, PERIOD)
    radio.step(0, 0.0, grid(1).repeat(2, axis=0), [0, 1])
    with pytest.raises(ValueError):
        radio.step(0, 0.0, grid(1).repeat(2, axis=0), [0, 1])
