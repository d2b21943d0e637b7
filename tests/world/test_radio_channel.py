"""world.radio_channel: counter-based draws, Bernoulli and Gilbert–Elliott statistics, latency,
overrides, range and blackouts — every decision a pure function of the message identity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.world.radio_channel import (
    Blackout,
    ChannelConfig,
    Link,
    LinkOverride,
    LinkSet,
    Loss,
    blacked_out,
    burst_lengths,
    delay_ticks,
    derive_key,
    expected_burst_length,
    ge_state,
    in_range,
    link_prefix,
    uniforms,
    uniforms_at,
)


def all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    s, r = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    m = s != r
    return s[m], r[m]


def run_links(cfg: ChannelConfig, n: int, seqs: int, purpose: str = "beacon") -> np.ndarray:
    """(seqs, L) lost flags over every ordered pair of n agents."""
    s, r = all_pairs(n)
    links = LinkSet(cfg, purpose, s, r)
    return np.array([links.decide(k).lost for k in range(seqs)])


# --- the draws --------------------------------------------------------------------------


def test_uniforms_are_in_unit_interval_and_uniform():
    u = uniforms(derive_key(3, "t"), np.arange(200_000), 5, 9)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert u.mean() == pytest.approx(0.5, abs=0.004)
    assert u.var() == pytest.approx(1 / 12, abs=0.002)
    # No structure between neighbouring identities.
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32), st.integers(-5, 10**6), st.integers(-5, 10**6), st.integers(-1, 10**6))
def test_a_draw_depends_only_on_its_identity(seed, s, r, n):
    key = derive_key(seed, "x")
    alone = uniforms(key, s, r, n)
    batch = uniforms(key, np.array([7, s, 3]), np.array([1, r, 2]), np.array([0, n, 5]))
    assert alone == batch[1]
    assert uniforms_at(link_prefix(key, np.array([s]), np.array([r])), n)[0] == alone


def test_keys_separate_seeds_and_purposes():
    ids = np.arange(1000)
    a = uniforms(derive_key(1, "beacon", "loss"), ids)
    assert not np.array_equal(a, uniforms(derive_key(2, "beacon", "loss"), ids))
    assert not np.array_equal(a, uniforms(derive_key(1, "sensor", "loss"), ids))
    assert np.array_equal(a, uniforms(derive_key(1, "beacon", "loss"), ids))


# --- none and Bernoulli -------------------------------------------------------------------


def test_none_loses_nothing_and_delays_nothing():
    links = LinkSet(ChannelConfig(seed=1), "beacon", *all_pairs(5))
    d = links.decide(0)
    assert not d.lost.any() and not d.delay.any() and d.bad is None
    assert links.lossless and links.instant


@pytest.mark.parametrize("p", [0.05, 0.3, 0.7])
def test_bernoulli_rate(p):
    lost = run_links(ChannelConfig(seed=11, default=Link(Loss("bernoulli", p=p))), 16, 400)
    n = lost.size  # 96 000 messages
    assert lost.mean() == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / n))
    # every link sees about the same rate
    per_link = lost.mean(axis=0)
    assert per_link.std() < 4 * np.sqrt(p * (1 - p) / len(lost))


def test_bernoulli_losses_are_independent_in_time():
    p = 0.3
    lost = run_links(ChannelConfig(seed=5, default=Link(Loss("bernoulli", p=p))), 10, 1000)
    prev, nxt = lost[:-1].ravel(), lost[1:].ravel()
    assert nxt[prev].mean() == pytest.approx(p, abs=0.015)  # P(lost | previous lost) = p
    assert np.mean(burst_lengths(lost[:, 0])) == pytest.approx(1 / (1 - p), rel=0.2)


def test_same_seed_same_losses_other_seed_other_losses():
    cfg = ChannelConfig(seed=4, default=Link(Loss("bernoulli", p=0.3)))
    a, b = run_links(cfg, 6, 50), run_links(cfg, 6, 50)
    assert np.array_equal(a, b)
    c = run_links(ChannelConfig(seed=5, default=cfg.default), 6, 50)
    assert not np.array_equal(a, c)


def test_verdict_does_not_depend_on_the_other_links():
    cfg = ChannelConfig(seed=9, default=Link(Loss("gilbert-elliott", p_gb=0.2, p_bg=0.3), latency=0.1, jitter=0.3))
    big = LinkSet(cfg, "beacon", *all_pairs(8))
    s, r = all_pairs(8)
    k = int(np.flatnonzero((s == 3) & (r == 6))[0])
    small = LinkSet(cfg, "beacon", np.array([3]), np.array([6]))
    for seq in range(60):
        a, b = big.decide(seq), small.decide(seq)
        assert a.lost[k] == b.lost[0] and a.delay[k] == b.delay[0] and a.bad[k] == b.bad[0]


# --- Gilbert–Elliott ----------------------------------------------------------------------


def test_gilbert_elliott_bursts_are_geometric():
    # loss_good = 0, loss_bad = 1: loss bursts are the bad sojourns, geometric with mean 1/p_bg;
    # gaps are the good sojourns, mean 1/p_gb.
    loss = Loss("gilbert-elliott", p_gb=0.05, p_bg=0.25, loss_good=0.0, loss_bad=1.0)
    lost = run_links(ChannelConfig(seed=2, default=Link(loss)), 8, 1500)  # 56 links x 1500 seqs
    bursts = [b for k in range(lost.shape[1]) for b in burst_lengths(lost[:, k])[1:-1]]
    gaps = [g for k in range(lost.shape[1]) for g in burst_lengths(~lost[:, k])[1:-1]]
    assert len(bursts) > 3000
    assert np.mean(bursts) == pytest.approx(expected_burst_length(loss), rel=0.06)
    assert np.mean(gaps) == pytest.approx(1 / loss.p_gb, rel=0.06)
    # geometric: P(length = 1) = p_bg, P(length = 2) = (1 - p_bg) p_bg
    b = np.array(bursts)
    assert np.mean(b == 1) == pytest.approx(loss.p_bg, abs=0.025)
    assert np.mean(b == 2) == pytest.approx((1 - loss.p_bg) * loss.p_bg, abs=0.025)
    # long-run loss = stationary P(bad) = p_gb / (p_gb + p_bg)
    assert lost.mean() == pytest.approx(loss.mean_loss, abs=0.02)
    assert loss.mean_loss == pytest.approx(1 / 6)


def test_gilbert_elliott_is_bursty_where_bernoulli_is_not():
    ge = Loss("gilbert-elliott", p_gb=0.05, p_bg=0.25)
    lost = run_links(ChannelConfig(seed=3, default=Link(ge)), 6, 1000)
    prev, nxt = lost[:-1].ravel(), lost[1:].ravel()
    assert nxt[prev].mean() == pytest.approx(1 - ge.p_bg, abs=0.03)  # P(lost | lost) = stay bad


def test_gilbert_elliott_loss_in_each_state():
    loss = Loss("gilbert-elliott", p_gb=0.1, p_bg=0.1, loss_good=0.1, loss_bad=0.6)
    s, r = all_pairs(8)
    links = LinkSet(ChannelConfig(seed=8, default=Link(loss)), "beacon", s, r)
    lost_good, lost_bad = [], []
    for k in range(800):
        d = links.decide(k)
        lost_good.append(d.lost[~d.bad])
        lost_bad.append(d.lost[d.bad])
    assert np.concatenate(lost_good).mean() == pytest.approx(0.1, abs=0.01)
    assert np.concatenate(lost_bad).mean() == pytest.approx(0.6, abs=0.015)
    assert loss.bad_fraction == pytest.approx(0.5)


def test_gilbert_elliott_incremental_state_equals_from_scratch():
    loss = Loss("gilbert-elliott", p_gb=0.3, p_bg=0.2)
    cfg = ChannelConfig(seed=21, default=Link(loss))
    s, r = all_pairs(4)
    links = LinkSet(cfg, "beacon", s, r)
    for seq in (0, 1, 2, 5, 6, 30):  # skipping sequence numbers steps the chain through them
        d = links.decide(seq)
        for k in range(len(s)):
            assert d.bad[k] == ge_state(21, "beacon", int(s[k]), int(r[k]), seq, loss)


def test_sequence_numbers_only_move_forward():
    links = LinkSet(ChannelConfig(seed=1, default=Link(Loss("bernoulli", p=0.5))), "beacon", *all_pairs(3))
    links.decide(4)
    links.decide(4)  # the same one again is fine
    with pytest.raises(ValueError, match="sequence number"):
        links.decide(3)


def test_gilbert_elliott_that_never_goes_bad_loses_what_good_loses():
    loss = Loss("gilbert-elliott", p_gb=0.0, p_bg=0.0, loss_good=0.0, loss_bad=1.0)
    assert loss.lossless and loss.bad_fraction == 0.0
    assert not run_links(ChannelConfig(seed=1, default=Link(loss)), 5, 50).any()


# --- latency, overrides, range, blackouts ------------------------------------------------


def test_latency_and_jitter():
    cfg = ChannelConfig(seed=6, default=Link(latency=0.1, jitter=0.3))
    links = LinkSet(cfg, "beacon", *all_pairs(10))
    delays = np.concatenate([links.decide(k).delay for k in range(100)])
    assert delays.min() >= 0.1 and delays.max() < 0.4
    assert delays.mean() == pytest.approx(0.25, abs=0.005)
    fixed = LinkSet(ChannelConfig(seed=6, default=Link(latency=0.2)), "beacon", *all_pairs(3)).decide(0).delay
    assert np.all(fixed == 0.2)


def test_delay_ticks_rounds_up_to_the_next_tick():
    assert delay_ticks(np.array([0.0, 1e-12, 0.1, 0.2, 0.2000000001, 0.21, 0.4]), 0.2).tolist() == [0, 0, 1, 1, 1, 2, 2]


def test_overrides_per_link_later_wins():
    cfg = ChannelConfig(seed=1, default=Link(Loss("bernoulli", p=0.0)), overrides=(
        LinkOverride(sender=2, loss=Loss("bernoulli", p=1.0)),            # everything 2 sends is lost
        LinkOverride(sender=2, receiver=3, loss=Loss("none")),             # ... except to 3
        LinkOverride(receiver=0, latency=0.4),                             # everything to 0 is slow
    ))
    s, r = all_pairs(5)
    d = LinkSet(cfg, "beacon", s, r).decide(0)
    for k in range(len(s)):
        assert d.lost[k] == (s[k] == 2 and r[k] != 3)
        assert d.delay[k] == (0.4 if r[k] == 0 else 0.0)
    assert cfg.link(2, 3).loss.model == "none" and cfg.link(2, 1).loss.p == 1.0 and cfg.link(1, 0).latency == 0.4


def test_in_range_and_blackouts():
    pos = np.array([[0.0, 0.0], [0.3, 0.4], [1.0, 1.0]])
    s, r = np.array([0, 0, 1, 2]), np.array([1, 2, 0, 1])
    assert in_range(pos, s, r, 0.5).tolist() == [True, False, True, False]
    assert in_range(pos, s, r, 0.49).tolist() == [False, False, False, False]
    assert in_range(pos, s, r, None).all()
    bl = (Blackout(agent=1, start=1.0, end=2.0), Blackout(agent=2, start=0.0, end=0.5))
    agents = np.array([0, 1, 2])
    assert blacked_out(bl, agents, 0.0).tolist() == [False, False, True]
    assert blacked_out(bl, agents, 1.0).tolist() == [False, True, False]
    assert blacked_out(bl, agents, 2.0).tolist() == [False, False, False]  # end is exclusive


def test_ideal_config():
    assert ChannelConfig().ideal
    assert not ChannelConfig(range=0.5).ideal
    assert not ChannelConfig(default=Link(latency=0.1)).ideal
    assert not ChannelConfig(blackouts=(Blackout(0, 0.0, 1.0),)).ideal
    assert not ChannelConfig(overrides=(LinkOverride(sender=1, loss=Loss("bernoulli", p=0.5)),)).ideal
    assert ChannelConfig(default=Link(Loss("bernoulli", p=0.0))).ideal
