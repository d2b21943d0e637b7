"""What a robot knows of its neighbours, and the incremental neighbour search (docs/model.md, Neighbours).

Pure: time is an argument, no I/O.

* :class:`Knowledge` — last known neighbour positions with the time they were true
  (the beacon's stamp), so their age is known; a neighbour not heard for longer than
  the expiry is forgotten.  An older beacon arriving late (latency with jitter) never
  overwrites a newer one.
* :func:`seek` — the search of Chao, Chen & Ren (Sec. V) and Cortés et al. (2004): start at
  radius ``start``, grow by ``step`` until the cell computed from the neighbours known
  within the radius is **certified** (R ≥ the certificate radius ≈ 2 × the largest
  distance from the robot to its cell, :func:`diffmas.world.voronoi.certificate_radius`).
  The radius cannot exceed the radio's ``limit``; a cell still uncertified there is
  cut down to what the robot can certify: the points within
  :func:`diffmas.world.voronoi.certifiable_reach` (≈ limit / 2) of it.  With no neighbour
  at all in broadcast mode that is all of Ω.

The search is *incremental* in the paper's sense — radii start, start + step, … — but
computes a cell only when a new neighbour enters the radius (in between, nothing
changes), so it costs at most one cell per known neighbour.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from diffmas.world.voronoi import certifiable_reach


@dataclass(frozen=True)
class Heard:
    """One beacon as the robot keeps it."""

    position: tuple[float, float]
    seq: int
    t: float
    """Simulated time at which the position was true (the beacon's stamp), s."""


class Knowledge:
    """Last known neighbour positions: for each robot id, the newest beacon heard.

    Kept as arrays indexed by robot id — seq (−1: unknown), stamp t (s; +inf: unknown),
    position (2,) — so that a tick's beacons are taken in one vectorised step
    (:meth:`hear_many`; with every robot in range that is N − 1 beacons per robot per tick).  :meth:`get` and
    :attr:`where` return :class:`Heard` values.  The ids known are kept between ticks
    (they change only when a robot is first heard or forgotten).
    """

    def __init__(self) -> None:
        self._seq = np.full(0, -1, dtype=np.int64)
        self._t = np.zeros(0)
        self._pos = np.zeros((0, 2))
        self._known: tuple[np.ndarray, tuple[int, ...]] | None = None
        """The ids known, as an array and a tuple (None: to be recomputed)."""
        self._senders: _Senders | None = None
        """What :meth:`take` derived from the last sender column it was given."""

    def _grow(self, top: int) -> None:
        """Make room for robot ids up to ``top``."""
        n = len(self._seq)
        if top < n:
            return
        size = max(top + 1, 2 * n)
        self._seq = np.concatenate([self._seq, np.full(size - n, -1, dtype=np.int64)])
        self._t = np.concatenate([self._t, np.full(size - n, np.inf)])
        self._pos = np.concatenate([self._pos, np.zeros((size - n, 2))])

    def _ids(self) -> np.ndarray:
        return self._known_ids()[0]

    def _known_ids(self) -> tuple[np.ndarray, tuple[int, ...]]:
        if self._known is None:
            ids = np.flatnonzero(self._seq >= 0)
            self._known = (ids, tuple(ids.tolist()))
        return self._known

    def _heard(self, a: int) -> Heard:
        return Heard((float(self._pos[a, 0]), float(self._pos[a, 1])), int(self._seq[a]), float(self._t[a]))

    @property
    def where(self) -> dict[int, Heard]:
        return {a: self._heard(a) for a in self._ids().tolist()}

    def get(self, agent: int) -> Heard | None:
        return self._heard(agent) if 0 <= agent < len(self._seq) and self._seq[agent] >= 0 else None

    def hear(self, agent: int, seq: int, t: float, position: tuple[float, float]) -> bool:
        """Keep a beacon if it is newer than what is known; return whether it was."""
        return bool(self.hear_many([agent], [seq], [t], [position])[0])

    def take(self, senders: np.ndarray, seqs: np.ndarray, ts: np.ndarray, positions: np.ndarray, me: int) -> int:
        """A tick's beacons, column-wise — (K,) senders and seqs (any integer dtype), (K,)
        stamps (s), (K, 2) positions — those not from ``me`` kept as :meth:`hear_many`
        keeps them; return how many were not from ``me``.

        A robot hears the same senders tick after tick, so what the sender column
        implies (who is not ``me``, whether a robot sends twice, room for the ids) is
        derived when the column changes, not every tick."""
        key = senders.tobytes()
        c = self._senders
        if c is None or c.key != key or c.dtype != senders.dtype or c.me != me:
            c = self._senders = _Senders.of(key, senders, me)
            if len(c.ids):
                self._grow(c.top)
        if c.mask is not None:
            seqs, ts, positions = seqs[c.mask], ts[c.mask], positions[c.mask]
        if len(c.ids):
            self._keep(c.ids, seqs, ts, positions, c.unique)
        return len(c.ids)

    def hear_many(self, agents: Sequence[int], seqs: Sequence[int], ts: Sequence[float],
                  positions: Sequence[tuple[float, float]]) -> np.ndarray:
        """Take K beacons at once, leaving what K calls of :meth:`hear` in order would;
        return the (K,) bool mask of the beacons now held.  An older beacon never
        overwrites a newer one; of two from one robot in the batch the newer wins."""
        a = np.asarray(agents, dtype=np.int64)
        if not len(a):
            return np.zeros(0, dtype=bool)
        self._grow(int(a.max()))
        return self._keep(a, np.asarray(seqs, dtype=np.int64), np.asarray(ts, dtype=float), _pairs(positions),
                          len(set(a.tolist())) == len(a))

    def _keep(self, a: np.ndarray, q: np.ndarray, ts: np.ndarray, positions: np.ndarray, unique: bool) -> np.ndarray:
        """:meth:`hear_many` of (K,) ids ``a`` (room made for them), seqs ``q``, stamps ``ts``
        and (K, 2) ``positions``; ``unique``: no id twice in ``a``."""
        if unique:
            # One beacon per robot (the usual batch): no robot's beacons to rank.
            before = self._seq[a]
            kept = q > before
            idx: np.ndarray | slice = slice(None) if np.logical_and.reduce(kept) else kept.nonzero()[0]
        else:
            # Per robot, the batch's newest beacon (the first of equal ones, as in order).
            order = np.lexsort((-np.arange(len(a)), q, a))
            last = np.ones(len(a), dtype=bool)
            last[:-1] = a[order[1:]] != a[order[:-1]]
            idx = order[last]
            idx = idx[q[idx] > self._seq[a[idx]]]
            kept = np.zeros(len(a), dtype=bool)
            kept[idx] = True
            before = self._seq[a[idx]]
        who = a[idx]
        if len(who) and np.minimum.reduce(before, axis=None) < 0:
            self._known = None  # a robot heard for the first time
        self._seq[who] = q[idx]
        self._t[who] = ts[idx]
        self._pos[who] = positions[idx]
        return kept

    def expire(self, now: float, expiry: float | None) -> list[int]:
        """Forget the neighbours whose knowledge is older than ``expiry`` s; return them."""
        if expiry is None:
            return []
        limit = now - expiry - 1e-9
        gone = (self._t < limit).nonzero()[0]  # an unknown robot's stamp is +inf
        if len(gone):
            self._seq[gone] = -1
            self._t[gone] = np.inf
            self._known = None
        return gone.tolist()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(K,) ids in increasing order and their (K, 2) positions."""
        ids = self._ids()
        return ids.copy(), self._pos[ids]

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`arrays` and :meth:`stamps` in one call: (K,) ids, (K, 2) positions, (K,) stamps (s)."""
        ids = self._ids()
        return ids.copy(), self._pos[ids], self._t[ids]

    def stamps(self) -> np.ndarray:
        """(K,) the stamp (s) of what is known of each neighbour, in the order of :meth:`arrays`."""
        return self._t[self._ids()]

    def ages(self, now: float) -> dict[int, float]:
        """id → age of what is known of it (s), in increasing id order."""
        ids = self._ids()
        return dict(zip(ids.tolist(), (now - self._t[ids]).tolist()))

    def seqs(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(ids, seq of the beacon each is known by), in increasing id order."""
        ids, known = self._known_ids()
        return known, tuple(self._seq[ids].tolist())


@dataclass(frozen=True)
class _Senders:
    """What one sender column implies for :meth:`Knowledge.take`."""

    key: bytes
    """The column's bytes."""
    dtype: np.dtype
    """The column's dtype (with the bytes, what identifies it)."""
    me: int
    mask: np.ndarray | None
    """(K,) bool: the beacons not from ``me`` (None: all of them)."""
    ids: np.ndarray
    """(K',) int64: their senders."""
    unique: bool
    """No sender twice."""
    top: int
    """The largest sender (-1: none)."""

    @staticmethod
    def of(key: bytes, senders: np.ndarray, me: int) -> _Senders:
        others = senders != me
        mask = None if others.all() else others
        ids = (senders if mask is None else senders[mask]).astype(np.int64)
        listed = ids.tolist()
        return _Senders(key, senders.dtype, me, mask, ids, len(set(listed)) == len(listed), max(listed, default=-1))


def _pairs(positions: Sequence[tuple[float, float]] | np.ndarray) -> np.ndarray:
    """(K, 2) float array of K (x, y) pairs.

    A list of tuples goes through ``np.fromiter`` over the flattened values: half the
    cost of numpy's nested-sequence conversion (what a tick's beacons arrive as).
    """
    if not isinstance(positions, np.ndarray):
        try:
            return np.fromiter(itertools.chain.from_iterable(positions), float, count=2 * len(positions)).reshape(-1, 2)
        except (TypeError, ValueError):
            pass  # not pairs of numbers: numpy's conversion says what it makes of them
    return np.asarray(positions, dtype=float).reshape(-1, 2)


@dataclass(frozen=True)
class SeekParams:
    start: float = 0.1
    """First search radius, domain lengths."""
    step: float = 0.05
    """Radius increment, domain lengths."""
    limit: float | None = None
    """The radio's range: the radius cannot grow past it (None: unlimited)."""

    def __post_init__(self) -> None:
        if not (self.start > 0.0 and self.step > 0.0 and (self.limit is None or self.limit > 0.0)):
            raise ValueError(f"bad search parameters {self}")


@dataclass(frozen=True)
class Sought:
    """The outcome of a search."""

    radius: float
    """The radius the search ended at, domain lengths."""
    certified: bool
    selected: np.ndarray
    """(K,) bool: the known neighbours within the radius (those the cell is built from)."""
    reach: float | None
    """Uncertified only: the cell is cut to the points within this distance (else None)."""
    cells: int
    """How many cells the search computed."""


Evaluate = Callable[[np.ndarray], float]
"""Given the (K,) selection of neighbours, the radius certifying the cell they define."""


def seek(distances: np.ndarray, params: SeekParams, certificate: Evaluate) -> Sought:
    """Grow the radius start, start + step, … until ``certificate(selected) <= radius``.

    ``distances`` (K,) are the known neighbours' distances from the robot.  Pure and
    bounded: at most K + 1 cells are evaluated.
    """
    d = np.asarray(distances, dtype=float)
    order = np.sort(d)
    start, step, limit = params.start, params.step, params.limit
    k = 0
    last_count = -1
    need = math.inf
    cells = 0
    for _ in range(2 * len(d) + 6):  # each pass adds a neighbour, meets the need or the limit
        radius = start + k * step
        capped = limit is not None and radius >= limit
        if capped:
            radius = float(limit)  # type: ignore[arg-type]
        count = int(np.searchsorted(order, radius, side="right"))
        if count != last_count:
            need = certificate(d <= radius)
            cells += 1
            last_count = count
        if radius >= need:
            return Sought(radius, True, d <= radius, None, cells)
        if capped:
            return Sought(radius, False, d <= radius, certifiable_reach(radius), cells)
        # The next radius at which something can change: a new neighbour, or the need met.
        nxt = min(need, float(order[count]) if count < len(order) else math.inf)
        if limit is not None:
            nxt = min(nxt, float(limit))
        k = max(k + 1, int(math.ceil((nxt - start) / step - 1e-12)))
    raise AssertionError("neighbour search did not terminate")  # pragma: no cover


def within(points: np.ndarray, centre: np.ndarray, reach: float) -> np.ndarray:
    """(M,) bool: the points within ``reach`` of ``centre`` (what an uncertified cell keeps)."""
    d = np.asarray(points, dtype=float) - np.asarray(centre, dtype=float)
    return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= reach * reach


def disk_polygon(centre: np.ndarray, reach: float, sides: int = 64) -> Iterable[tuple[np.ndarray, float]]:
    """Half-planes (normal, offset) of the regular polygon inscribed in the disk of ``reach``."""
    c = np.asarray(centre, dtype=float)
    inner = reach * math.cos(math.pi / sides)
    for k in range(sides):
        a = 2.0 * math.pi * k / sides
        n = np.array([math.cos(a), math.sin(a)])
        yield n, float(n @ c) + inner
