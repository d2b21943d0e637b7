"""Simulated time of a raw JSON payload, fast (no full decode): MCAP publish_time.

A message's simulated time is its ``t`` field when it is a number, the last entry
when ``t`` is a list (a status covers (t_prev, t_now]); a message with only a
``tick`` (a Command recorded before Commands carried ``t``) gets the time of that
tick as other messages told it; anything else (Start, Shutdown, RunInfo) gets
the latest simulated time seen so far.  Only the first bytes of a payload are
searched for the fields, so a 20 kB sensor message costs as little as a beacon.
"""

from __future__ import annotations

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
        # Fast paths for the two common shapes, {"t":X,... and {"tick":N,"t":X,...
        if payload.startswith(b'{"t":'):
            k = payload.find(b",", 5, 64)
            if k == -1:
                k = payload.find(b"}", 5, 64)
            try:
                t = float(payload[5:k])
            except ValueError:
                return self._slow(payload)
            if 0.0 <= t < T_MAX:
                if t > self.latest:
                    self.latest = t
                return t
        elif payload.startswith(b'{"tick":'):
            j = payload.find(b",", 8, 32)
            if j != -1 and payload.startswith(b'"t":', j + 1) and payload[j + 5:j + 6] != b"[":
                k = payload.find(b",", j + 5, j + 64)
                try:
                    tick, t = int(payload[8:j]), float(payload[j + 5:k])
                except ValueError:
                    return self._slow(payload)
                if 0.0 <= t < T_MAX and tick >= 0:
                    if tick not in self.ticks:
                        self.ticks[tick] = t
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
