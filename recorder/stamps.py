"""Simulated time of a raw JSON payload, fast (no full decode): MCAP publish_time.

A message's simulated time is its ``t`` field when it is a number, the last entry
when ``t`` is a list (a status covers (t_prev, t_now]); a message with only a
``tick`` (a Command recorded before Commands carried ``t``) gets the time of that
tick as other messages told it; anything else (Start, Shutdown, RunInfo) gets
the latest simulated time seen so far.  Only the first bytes of a payload are
searched for the fields, so a 20 kB sensor message costs as little as a beacon.
"""

from __future__ import annotations

import re

_FAST = re.compile(rb'\{(?:"tick":([0-9]{1,19}),)?"t":([0-9][0-9.eE+-]{0,40})[,}]').match
"""A payload that opens with its time: group 1 the tick (if any), group 2 ``t`` (≥ 0)."""
T_MAX = 1.8e10
"""Largest simulated time stamped (s): MCAP times are uint64 ns (2^64 ns ≈ 584 years);
a payload claiming more gets the latest time seen instead."""
_T = b'"t":'
_TICK = b'"tick":'
_HEAD = 96
_ENDS = (b",", b"}", b"]")


def _number(payload: bytes, start: int) -> float | None:
    end = len(payload)
    for ch in _ENDS:
        k = payload.find(ch, start, start + 40)
        if k != -1 and k < end:
            end = k
    try:
        return float(payload[start:end])
    except ValueError:
        return None


class Stamper:
    """Keeps the tick → time map and the latest time; ``stamp`` returns ns."""

    def __init__(self) -> None:
        self.latest = 0.0
        self.ticks: dict[int, float] = {}

    def sim_time(self, payload: bytes) -> float:
        # One regular-expression match (C code) for the two shapes every timed bus
        # message has, {"t":X,... and {"tick":N,"t":X,...; anything else: _slow.
        m = _FAST(payload)
        if m is not None:
            try:
                t = float(m.group(2))
            except ValueError:
                return self._slow(payload)
            if t < T_MAX:
                tick = m.group(1)
                if tick is not None:
                    n = int(tick)
                    if n not in self.ticks:
                        self.ticks[n] = t
                if t > self.latest:
                    self.latest = t
                return t
        return self._slow(payload)

    def _slow(self, payload: bytes) -> float:
        t: float | None = None
        k = payload.find(_T, 0, _HEAD)
        if k != -1:
            k += len(_T)
            if payload[k:k + 1] == b"[":
                end = payload.find(b"]", k)
                if end > k + 1:
                    comma = payload.rfind(b",", k, end)
                    t = _number(payload, (comma if comma != -1 else k) + 1)
            else:
                t = _number(payload, k)
        tick: int | None = None
        j = payload.find(_TICK, 0, _HEAD)
        if j != -1:
            v = _number(payload, j + len(_TICK))
            # finite and in range: a payload may say anything (``1e999`` is inf)
            tick = int(v) if v is not None and 0 <= v < 1e18 else None
        if t is not None and 0.0 <= t < T_MAX:
            if tick is not None and tick not in self.ticks and payload.find(b'"t":[', 0, _HEAD) == -1:
                self.ticks[tick] = t
            if t > self.latest:
                self.latest = t
            return t
        if tick is not None and tick in self.ticks:
            return self.ticks[tick]
        return self.latest

    def stamp(self, payload: bytes) -> int:
        return int(round(self.sim_time(payload) * 1e9))


def sim_ns(t: float) -> int:
    """Simulated time ``t`` (s) as an MCAP time (ns); ValueError outside [0, T_MAX)."""
    if not 0.0 <= t < T_MAX:
        raise ValueError(f"simulated time {t!r} s is outside [0, {T_MAX:g}) s")
    return int(round(t * 1e9))
