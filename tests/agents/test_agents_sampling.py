"""agents.sampling: sensor → agent sample loss and latency, receiver-side, with the last
known reading standing in for a missing one."""

from __future__ import annotations

import numpy as np
import pytest

from diffmas.agents.sampling import SampleChannel
from diffmas.world.radio_channel import Blackout, ChannelConfig, Link, Loss

M = 841


def readings(k: int) -> np.ndarray:
    return np.arange(M, dtype=float) + 1000.0 * k


def test_ideal_channel_passes_readings_through():
    ch = SampleChannel(ChannelConfig(seed=1), agent=0, n_sensors=M, period=0.2)
    r = readings(3)
    got, n = ch.receive(0, 0.4, r)
    assert ch.ideal and n == M and np.array_equal(got, r)


def test_bernoulli_sample_loss_keeps_the_last_known_reading():
    ch = SampleChannel(ChannelConfig(seed=2, default=Link(Loss("bernoulli", p=0.3))), agent=4, n_sensors=M, period=0.2)
    counts = []
    prev = np.zeros(M)
    for k in range(40):
        got, n = ch.receive(k, 0.4 + 0.2 * k, readings(k))
        fresh = got == readings(k)
        assert n == int(fresh.sum())
        assert np.array_equal(got[~fresh], prev[~fresh])  # missing -> what was known before
        counts.append(n)
        prev = got
    assert 1 - np.sum(counts) / (40 * M) == pytest.approx(0.3, abs=0.01)


def test_sample_loss_is_per_agent_and_reproducible():
    cfg = ChannelConfig(seed=2, default=Link(Loss("bernoulli", p=0.5)))
    a = SampleChannel(cfg, agent=1, n_sensors=M, period=0.2).receive(0, 0.4, readings(0))[0]
    b = SampleChannel(cfg, agent=1, n_sensors=M, period=0.2).receive(0, 0.4, readings(0))[0]
    c = SampleChannel(cfg, agent=2, n_sensors=M, period=0.2).receive(0, 0.4, readings(0))[0]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert set(np.unique(a[a != readings(0)])) == {0.0}  # nothing known before the first tick


def test_sample_latency_and_blackout():
    cfg = ChannelConfig(seed=1, default=Link(latency=0.2), blackouts=(Blackout(agent=0, start=1.0, end=1.2),))
    ch = SampleChannel(cfg, agent=0, n_sensors=M, period=0.2)
    got, n = ch.receive(0, 0.4, readings(0))
    assert n == 0 and not got.any()
    got, n = ch.receive(1, 0.6, readings(1))
    assert n == M and np.array_equal(got, readings(0))  # one tick late
    ch.receive(2, 0.8, readings(2))
    got, n = ch.receive(3, 1.0, readings(3))  # dark: hears nothing, keeps what it knew
    assert n == 0 and np.array_equal(got, readings(1))
    got, n = ch.receive(4, 1.2, readings(4))
    assert n == M and np.array_equal(got, readings(3))
