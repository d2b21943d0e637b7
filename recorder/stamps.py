"""Simulated time of a raw JSON payload, fast (no full decode): MCAP publish_time.

A message's simulated time is its ``t`` field when it is a number, the last entry
when ``t`` is a list (a status covers (t_prev, t_now]); a message with only a
``tick`` (a Command recorded before Commands carried ``t``) gets the time of that
tick as other messages told it; anything else (Start, Shutdown, RunInfo) gets
the latest simulated time seen so far.  Only the first bytes of a payload are
searched for the fields, so a 20 kB sensor message costs as little as a beacon.
The bus's own timed messages also carry their time in the Zenoh attachment
(:mod:`diffmas.bus.zenoh_bus`); :meth:`Stamper.stamp_batch` takes those as given and reads
only the other payloads (given times move the latest time but teach no ticks).

Without given times :meth:`Stamper.stamp_batch` stamps a whole batch with numpy, with
the same result as :meth:`Stamper.stamp` on each payload in turn (and the same ticks
and latest time after).  It reads the usual shapes itself, ``{"t":D[.D],`` and
``{"tick":N,"t":D[.D],`` with at most 17 digits in the time: when those digits make
an integer M <= 2^53, M / 10^k with both exact in binary is one IEEE division,
correctly rounded, which is what ``float()`` returns (Clinger's fast path).  Every
other payload goes through :meth:`Stamper.stamp` at its place in the batch.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

import numpy as np

_FAST = re.compile(rb'\{(?:"tick":([0-9]{1,19}),)?"t":([0-9][0-9.eE+-]{0,40})[,}]').match
"""A payload that opens with its time: group 1 the tick (if any), group 2 ``t`` (≥ 0)."""
T_MAX = 1.8e10
"""Largest simulated time stamped (s): MCAP times are uint64 ns (2^64 ns ≈ 584 years);
a payload claiming more gets the latest time seen instead."""
_T = b'"t":'
_TICK = b'"tick":'
_HEAD = 96
_ENDS = (b",", b"}", b"]")

Window = Callable[[np.ndarray, np.ndarray, int], np.ndarray]
"""``window(rows, at, width)``: bytes ``at[i]`` to ``at[i] + width`` of payload ``rows[i]``
(uint8, shape (len(rows), width)).  Past a payload's end the next byte must be one that
no time or prefix read here contains (not a digit, nor any of ``{}".,:tick``: a zero, or
the next MCAP record's opcode); what follows it is never read."""
_W = 19  # columns read as one number: 17 digits, a dot, the byte after
_P10 = np.array([10 ** i for i in range(_W + 1)], dtype=np.uint64)
_SPLIT = 10  # columns 0-9 and 10-18: each half's digits sum exactly in float64 (< 10^10 < 2^53)
_HALVES = np.zeros((2, _W))
_HALVES[0, :_SPLIT] = [10.0 ** (_SPLIT - 1 - j) for j in range(_SPLIT)]  # column j: 10^(9 - j) ...
_HALVES[1, _SPLIT:] = [10.0 ** (_W - 1 - j) for j in range(_SPLIT, _W)]  # ... and 10^(18 - j)
_HIGH = np.uint64(10 ** (_W - _SPLIT))  # the first half's place: 10^9
_P10F = np.array([float(10 ** i) for i in range(_W + 1)])  # exact up to 10^22
_DIGITS = 17
_ROW = np.arange(_W)


def in_range(t: np.ndarray) -> np.ndarray:
    """Which simulated times (s, float64) are stamped as they are: in [0, T_MAX) (not NaN)."""
    return (t >= 0.0) & (t < T_MAX)


def _word(raw: bytes, mask: int = 2 ** 64 - 1) -> tuple[int, int]:
    """(value, mask) that an 8-byte little-endian window must show, masked, to open with ``raw``."""
    m = mask & (2 ** (8 * len(raw)) - 1)
    return int.from_bytes(raw.ljust(8, b"\0"), "little"), m


_T_OPEN = _word(b'{"t":')
_TICK_OPEN = _word(b'{"tick":')
_THEN_T = _word(b',"t":')


def _opens(win8: np.ndarray, word: tuple[int, int]) -> np.ndarray:
    """Rows of an (n, 8) window that open with ``word`` (see :func:`_word`)."""
    return (win8.view("<u8")[:, 0] & np.uint64(word[1])) == np.uint64(word[0])


def _place_value(digit: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Each column's first ``length`` digits at place values 10^(18 - row) (uint64, exact).

    As two float64 sums (one BLAS product) of up to 10 digits each, both exact, joined
    in uint64: cheaper than the uint64 product (numpy has no BLAS for integers)."""
    halves = _HALVES[:, :len(digit)] @ np.multiply(digit, _ROW[:len(digit), None] < length, dtype=np.float64)
    return halves[0].astype(np.uint64) * _HIGH + halves[1].astype(np.uint64)


def _decimal(col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``D[.D]`` then ``,`` or ``}`` at the start of each column of ``col`` (19, n): (value, ok).

    At place values 10^(18 - position), with the dot read as a 0, the digits sum to
    S = I * 10^(19 - point) + F * 10^(19 - end) (I before the dot, F after it), so
    I = S // 10^(19 - point) and M = I * 10^k + F: no per-number shift of the bytes.
    """
    rows = np.arange(col.shape[1])
    digit = col - 48  # uint8: below '0' wraps past 9
    point = (digit < 10).argmin(axis=0)  # 0 when all are digits: too long, refused below
    dotted = col[point, rows] == 46
    digit[point[dotted], rows[dotted]] = 0  # read on through the dot
    end = (digit < 10).argmin(axis=0)
    after = col[end, rows]
    ok = (point > 0) & ((after == 44) | (after == 125)) & (end - dotted <= _DIGITS)
    total = _place_value(digit, end)
    whole = total // _P10[_W - point]
    frac = np.where(dotted, end - point - 1, 0)
    mantissa = whole * _P10[frac] + (total - whole * _P10[_W - point]) // _P10[_W - end]
    ok &= mantissa <= 2 ** 53
    return mantissa.astype(np.float64) / _P10F[frac], ok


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

    def stamp_batch(self, window: Window, payloads: Sequence[bytes], given: np.ndarray | None = None) -> np.ndarray:
        """:meth:`stamp` of every payload in turn: ns, uint64, shape (n,); ``window`` reads
        the payloads' bytes (:data:`Window`).

        ``given``: simulated times (s, float64, shape (n,); NaN: none) the publishers sent
        beside the payloads (the bus's timed attachment, the same number as the payload's
        ``t``).  A message with one is stamped with it, as if its payload had said it, so
        a batch where every message has one reads no payload at all; where the given time
        is not one in [0, T_MAX) the payload is read instead.
        Only messages stamped from their payloads teach the tick → time map (which serves
        messages with a tick and no time: a Status of no samples, or a Command recorded
        before Commands carried ``t``).
        """
        n = len(payloads)
        valid: np.ndarray | None = None
        rows = np.arange(n)  # the messages whose payloads are read
        if given is not None:
            valid = in_range(given)
            if valid.all():
                top = float(given.max()) if n else 0.0
                if top > self.latest:
                    self.latest = top
                return np.rint(given * 1e9).astype(np.uint64)
            rows = np.flatnonzero(~valid)
        m = len(rows)
        head = window(rows, np.zeros(m, np.int64), 8)
        at = np.full(m, 5)
        read_ok = _opens(head, _T_OPEN)
        ticked = np.flatnonzero(_opens(head, _TICK_OPEN))  # positions in rows
        if len(ticked):  # {"tick":N,"t":
            digit = np.ascontiguousarray(window(rows[ticked], np.full(len(ticked), 8), _W).T) - 48
            end = (digit < 10).argmin(axis=0)  # 0 when all are: refused
            fits = (end > 0) & _opens(window(rows[ticked], end + 8, 8), _THEN_T)
            tick_no = (_place_value(digit, end) // _P10[_W - end])[fits]
            ticked, end = ticked[fits], end[fits]
            at[ticked] = end + 13
            read_ok[ticked] = True
        t_read, read = _decimal(np.ascontiguousarray(window(rows, at, _W).T))
        read_ok &= read & (t_read < T_MAX)
        if valid is None:
            t, ok = t_read, read_ok
        else:  # the given times where valid, what the payloads say elsewhere
            t = np.where(valid, given, 0.0)  # type: ignore[arg-type]
            t[rows] = t_read
            ok = valid.copy()
            ok[rows] = read_ok
        ticked = rows[ticked]  # positions in the batch, ascending
        stamps = np.rint(np.where(ok, t, 0.0) * 1e9).astype(np.uint64)
        if len(ticked):
            keep = ok[ticked]
            ticked, tick_no = ticked[keep], tick_no[keep]
        # In order: the times read here between the payloads stamped one by one, so that
        # each of those sees the latest time and the ticks known at its place.
        pos = 0
        for i in np.flatnonzero(~ok).tolist() + [n]:
            if i > pos:
                top = float(t[pos:i].max())
                if top > self.latest:
                    self.latest = top
                if len(ticked):
                    a, b = np.searchsorted(ticked, (pos, i))
                    setdefault = self.ticks.setdefault
                    for k, v in zip(tick_no[a:b].tolist(), t[ticked[a:b]].tolist()):
                        setdefault(k, v)
            if i < n:
                stamps[i] = self.stamp(payloads[i])
            pos = i + 1
        return stamps


def payload_window(payloads: Sequence[bytes]) -> Window:
    """A :data:`Window` over a list of payloads (one slice each: for tests and small batches)."""
    def window(rows: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
        out = np.zeros((len(rows), width), np.uint8)
        for k, (i, a) in enumerate(zip(rows.tolist(), at.tolist())):
            part = payloads[i][a:a + width]
            out[k, :len(part)] = np.frombuffer(part, np.uint8)
        return out
    return window


def sim_ns(t: float) -> int:
    """Simulated time ``t`` (s) as an MCAP time (ns); ValueError outside [0, T_MAX)."""
    if not 0.0 <= t < T_MAX:
        raise ValueError(f"simulated time {t!r} s is outside [0, {T_MAX:g}) s")
    return int(round(t * 1e9))
