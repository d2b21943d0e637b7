"""Sensor → agent samples as the receiving agent sees them (pure; docs/model.md, Channel models).

The plant publishes every sensor sample in the tick; the channel acts receiver-side,
in the agent, so that one broadcast serves every agent and each agent's losses are its
own — still a pure function of (seed, sensor, agent, tick), hence reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from diffmas.world.radio_channel import ChannelConfig, LinkSet, blacked_out, delay_ticks


@dataclass
class SampleChannel:
    """Sensor → agent samples as one receiver sees them (pure).

    Each sample of sensor j at tick k is a message j → agent with sequence number k;
    the channel drops or delays it; a reading that has not arrived is replaced by the
    last reading of that sensor that has (0 before any).  The agent's blackout windows
    silence its receiver for samples too.
    """

    cfg: ChannelConfig
    agent: int
    n_sensors: int
    period: float
    last: np.ndarray = field(init=False)
    last_seq: np.ndarray = field(init=False)
    _flight: dict[int, list[tuple[np.ndarray, np.ndarray, int]]] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.links = LinkSet(self.cfg, "sensor", np.arange(self.n_sensors),
                             np.full(self.n_sensors, self.agent), apply_overrides=False)
        self.last = np.zeros(self.n_sensors)
        self.last_seq = np.full(self.n_sensors, -1, dtype=np.int64)
        self.ideal = self.links.lossless and self.links.instant and not any(
            b.agent == self.agent for b in self.cfg.blackouts)

    def receive(self, tick: int, t: float, readings: np.ndarray) -> tuple[np.ndarray, int]:
        """(the readings the agent acts on, how many samples arrived) at ``tick``."""
        readings = np.asarray(readings, dtype=float)
        if self.ideal:
            return readings, len(readings)
        dec = self.links.decide(tick)
        going = ~dec.lost
        after = delay_ticks(dec.delay, self.period)
        now = going & (after == 0)
        for a in np.unique(after[going & (after > 0)]).tolist():
            idx = np.flatnonzero(going & (after == a))
            self._flight.setdefault(tick + a, []).append((idx, readings[idx].copy(), tick))
        arrived = [(np.flatnonzero(now), readings[now], tick)] + self._flight.pop(tick, [])
        if blacked_out(self.cfg.blackouts, np.array([self.agent]), t)[0]:
            return self.last.copy(), 0
        count = 0
        for idx, vals, seq in arrived:
            newer = self.last_seq[idx] < seq
            self.last[idx[newer]] = vals[newer]
            self.last_seq[idx[newer]] = seq
            count += len(idx)
        return self.last.copy(), count
