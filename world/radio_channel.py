"""Channel models of the simulated radio (docs/model.md, Channel models): pure link models, no I/O, no clock.

What the simulated network does to agent↔agent beacons and to sensor→agent samples:

* **loss** — ``none``; ``bernoulli`` (each message lost with probability ``p``);
  ``gilbert-elliott`` (a two-state Markov chain per link, good ↔ bad with transition
  probabilities ``p_gb`` / ``p_bg`` per sequence number, loss probability
  ``loss_good`` / ``loss_bad`` in each state);
* **latency** in simulated seconds plus **jitter**: a message's delay is
  ``latency + jitter · u`` with u uniform in [0, 1), so it arrives at a later tick;
* **range** limit (the radio reaches ``range`` domain lengths; positions at send time);
* **per-link overrides** (``sender`` → ``receiver``, either may be "any");
* **blackout windows** per agent: its radio neither sends nor receives in [start, end).

Every decision is a pure function of (scenario seed, purpose, sender, receiver,
sequence number) — and of the positions for the range limit: a counter-based hash
(SplitMix64 finalizer over a key derived from the seed and purpose names as
:func:`diffmas.world.seeds.stream` derives its streams) gives one uniform per message identity.
So a lossy run reproduces bit for bit, whatever the process scheduling.  The
Gilbert–Elliott state of a link at sequence number n is the chain started from its
stationary distribution (draw at n = −1… folded into n = 0) and stepped by one draw per
sequence number; :class:`LinkSet` evolves it incrementally, :func:`ge_state` recomputes
it from scratch (the two agree by construction; a test checks it).

Units: times in simulated seconds, lengths in domain lengths, probabilities in [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from diffmas.world.seeds import seed_sequence

LossKind = Literal["none", "bernoulli", "gilbert-elliott"]

# --------------------------------------------------------------------------------------
# Counter-based uniforms
# --------------------------------------------------------------------------------------

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 2.0 ** -53


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer (a bijection of uint64 with full avalanche)."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def derive_key(seed: int, *names: str | int) -> int:
    """A 64-bit key for (seed, names...), from the seed sequence :func:`diffmas.world.seeds.stream` uses."""
    return int(seed_sequence(seed, *names).generate_state(2, np.uint64)[0])


def uniforms(key: int, *ids: np.ndarray | int) -> np.ndarray:
    """One uniform in [0, 1) per element of the broadcast ``ids`` (integers, may be < 0).

    A pure function of (key, ids): the same identity always gives the same number.
    """
    arrays = np.broadcast_arrays(*(np.asarray(i, dtype=np.int64) for i in ids))
    with np.errstate(over="ignore"):
        h = np.full(arrays[0].shape, np.uint64(key), dtype=np.uint64)
        for a in arrays:
            h = _mix(h ^ _mix(a.astype(np.uint64)))
    return (h >> _S11).astype(np.float64) * _TO_UNIT


def link_prefix(key: int, senders: np.ndarray, receivers: np.ndarray) -> np.ndarray:
    """The hash state of :func:`uniforms` after (key, sender, receiver), for reuse per seq."""
    s, r = np.broadcast_arrays(np.asarray(senders, dtype=np.int64), np.asarray(receivers, dtype=np.int64))
    with np.errstate(over="ignore"):
        h = np.full(s.shape, np.uint64(key), dtype=np.uint64)
        h = _mix(h ^ _mix(s.astype(np.uint64)))
        return _mix(h ^ _mix(r.astype(np.uint64)))


def uniforms_at(prefix: np.ndarray, seq: int) -> np.ndarray:
    """``uniforms(key, senders, receivers, seq)`` from ``link_prefix(key, senders, receivers)``."""
    with np.errstate(over="ignore"):
        h = _mix(prefix ^ _mix(np.asarray([seq], dtype=np.int64).astype(np.uint64)))
    return (h >> _S11).astype(np.float64) * _TO_UNIT


# --------------------------------------------------------------------------------------
# Configuration (plain frozen dataclasses; diffmas.scenario validates the user's values)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Loss:
    """A loss model.  ``bernoulli`` uses ``p``; ``gilbert-elliott`` the other four."""

    model: LossKind = "none"
    p: float = 0.0
    p_gb: float = 0.0
    """P(good → bad) per sequence number."""
    p_bg: float = 1.0
    """P(bad → good) per sequence number."""
    loss_good: float = 0.0
    loss_bad: float = 1.0

    @property
    def lossless(self) -> bool:
        if self.model == "none":
            return True
        if self.model == "bernoulli":
            return self.p == 0.0
        return self.loss_good == 0.0 and (self.loss_bad == 0.0 or self.p_gb == 0.0)

    @property
    def bad_fraction(self) -> float:
        """Stationary P(bad) of the Gilbert–Elliott chain (0 if it never leaves good)."""
        total = self.p_gb + self.p_bg
        return self.p_gb / total if total > 0.0 else 0.0

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of messages lost."""
        if self.model == "none":
            return 0.0
        if self.model == "bernoulli":
            return self.p
        b = self.bad_fraction
        return (1.0 - b) * self.loss_good + b * self.loss_bad


@dataclass(frozen=True)
class Link:
    """The model of one directed link: loss, then a delay of latency + jitter · U[0, 1)."""

    loss: Loss = field(default_factory=Loss)
    latency: float = 0.0
    jitter: float = 0.0

    @property
    def ideal(self) -> bool:
        return self.loss.lossless and self.latency == 0.0 and self.jitter == 0.0


@dataclass(frozen=True)
class LinkOverride:
    """Replaces parts of the default link model on matching links (None: any / inherit)."""

    sender: int | None = None
    receiver: int | None = None
    loss: Loss | None = None
    latency: float | None = None
    jitter: float | None = None


@dataclass(frozen=True)
class Blackout:
    """Agent ``agent``'s radio is off (sends and hears nothing) for t in [start, end)."""

    agent: int
    start: float
    end: float


@dataclass(frozen=True)
class ChannelConfig:
    """Everything the channel needs, for one purpose (beacons, or sensor samples)."""

    seed: int = 0
    default: Link = field(default_factory=Link)
    overrides: tuple[LinkOverride, ...] = ()
    range: float | None = None
    """Radio range (domain lengths); None: unlimited (broadcast)."""
    blackouts: tuple[Blackout, ...] = ()

    def link(self, sender: int, receiver: int) -> Link:
        """The resolved model of link sender → receiver (later overrides win)."""
        loss, lat, jit = self.default.loss, self.default.latency, self.default.jitter
        for o in self.overrides:
            if (o.sender is None or o.sender == sender) and (o.receiver is None or o.receiver == receiver):
                loss = o.loss if o.loss is not None else loss
                lat = o.latency if o.latency is not None else lat
                jit = o.jitter if o.jitter is not None else jit
        return Link(loss, lat, jit)

    @property
    def ideal(self) -> bool:
        """No loss, no delay, no range limit, no blackout anywhere."""
        return (self.default.ideal and self.range is None and not self.blackouts
                and all(self.link(o.sender or 0, o.receiver or 0).ideal for o in self.overrides))


def blacked_out(blackouts: Sequence[Blackout], agents: np.ndarray, t: float) -> np.ndarray:
    """(K,) whether each of ``agents`` has its radio off at time ``t``."""
    agents = np.asarray(agents, dtype=np.int64)
    out = np.zeros(agents.shape, dtype=bool)
    for b in blackouts:
        if b.start <= t < b.end:
            out |= agents == b.agent
    return out


def in_range(positions: np.ndarray, senders: np.ndarray, receivers: np.ndarray, radius: float | None) -> np.ndarray:
    """(K,) whether receiver is within ``radius`` of sender (positions (N, 2)); None: always."""
    if radius is None:
        return np.ones(np.shape(senders), dtype=bool)
    d = positions[senders] - positions[receivers]
    return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= radius * radius


def delay_ticks(delay: np.ndarray, period: float) -> np.ndarray:
    """Ticks until a message sent at a tick with ``delay`` s arrives (first tick at or after)."""
    return np.ceil(np.asarray(delay) / period - 1e-9).astype(np.int64).clip(min=0)


# --------------------------------------------------------------------------------------
# Decisions over a set of links
# --------------------------------------------------------------------------------------

_BERNOULLI, _GE, _NONE = 0, 1, 2


@dataclass(frozen=True)
class Decisions:
    """The channel's verdict on the messages of one sequence number over a link set."""

    lost: np.ndarray
    """(L,) bool: the loss model drops it."""
    delay: np.ndarray
    """(L,) float: seconds until it arrives (if not lost)."""
    bad: np.ndarray | None = None
    """(L,) bool: Gilbert–Elliott state (None when no link uses that model)."""


class LinkSet:
    """The channel model over fixed directed links ``senders[k] → receivers[k]``.

    ``decide(seq)`` gives each link's verdict on its message with sequence number
    ``seq``.  Decisions are pure functions of (seed, purpose, sender, receiver, seq);
    the only state is each link's Gilbert–Elliott chain, which is stepped once per
    sequence number, so ``seq`` must not decrease between calls (it may skip: the chain
    is stepped through the skipped numbers).
    """

    def __init__(self, cfg: ChannelConfig, purpose: str, senders: np.ndarray, receivers: np.ndarray,
                 apply_overrides: bool = True) -> None:
        self.senders = np.asarray(senders, dtype=np.int64)
        self.receivers = np.asarray(receivers, dtype=np.int64)
        n = len(self.senders)
        d = cfg.default
        kind = np.full(n, _code(d.loss), dtype=np.int8)
        p = np.full(n, d.loss.p)
        p_gb, p_bg = np.full(n, d.loss.p_gb), np.full(n, d.loss.p_bg)
        lg, lb = np.full(n, d.loss.loss_good), np.full(n, d.loss.loss_bad)
        lat, jit = np.full(n, d.latency), np.full(n, d.jitter)
        for o in cfg.overrides if apply_overrides else ():
            m = np.ones(n, dtype=bool)
            if o.sender is not None:
                m &= self.senders == o.sender
            if o.receiver is not None:
                m &= self.receivers == o.receiver
            if o.loss is not None:
                kind[m] = _code(o.loss)
                p[m], p_gb[m], p_bg[m] = o.loss.p, o.loss.p_gb, o.loss.p_bg
                lg[m], lb[m] = o.loss.loss_good, o.loss.loss_bad
            if o.latency is not None:
                lat[m] = o.latency
            if o.jitter is not None:
                jit[m] = o.jitter
        self.kind, self.p, self.p_gb, self.p_bg, self.loss_good, self.loss_bad = kind, p, p_gb, p_bg, lg, lb
        self.latency, self.jitter = lat, jit
        self._ge = kind == _GE
        self._any_ge = bool(self._ge.any())
        self._any_loss = bool(((kind == _BERNOULLI) & (p > 0.0)).any() or self._any_ge)
        self._any_jitter = bool((jit > 0.0).any())
        self._any_delay = bool((lat > 0.0).any() or self._any_jitter)

        def key(what: str) -> int:
            return derive_key(cfg.seed, "channel", purpose, what)

        s_, r_ = self.senders, self.receivers
        self._h_loss = link_prefix(key("loss"), s_, r_) if self._any_loss else None
        self._h_delay = link_prefix(key("delay"), s_, r_) if self._any_jitter else None
        ge = self._ge
        self._k_init = key("ge-init")
        self._h_step = link_prefix(key("ge-step"), s_[ge], r_[ge]) if self._any_ge else None
        self._ge_pgb, self._ge_pbg = p_gb[ge], p_bg[ge]
        self.seq = -1
        self.bad = np.zeros(n, dtype=bool)

    @property
    def lossless(self) -> bool:
        return not self._any_loss

    @property
    def instant(self) -> bool:
        return not self._any_delay

    def _advance(self, seq: int) -> None:
        if self._h_step is None or seq <= self.seq:  # None: no Gilbert-Elliott link
            return
        ge = self._ge
        bad = self.bad[ge]
        start = self.seq + 1
        if self.seq < 0:
            bad = ge_initial(self._k_init, self.senders[ge], self.receivers[ge], self._ge_pgb, self._ge_pbg)
            start = 1
        for n in range(start, seq + 1):
            u = uniforms_at(self._h_step, n)
            bad = np.where(bad, u >= self._ge_pbg, u < self._ge_pgb)
        self.bad[ge] = bad
        self.seq = seq

    def decide(self, seq: int) -> Decisions:
        """The verdict on every link's message number ``seq`` (seq ≥ the previous one)."""
        if seq < self.seq:
            raise ValueError(f"sequence number {seq} after {self.seq}: the chain only moves forward")
        n = len(self.senders)
        if self._h_loss is not None:  # None: no lossy link
            self._advance(seq)
            u = uniforms_at(self._h_loss, seq)
            thresh = np.where(self.kind == _BERNOULLI, self.p,
                              np.where(self.bad, self.loss_bad, self.loss_good))
            thresh[self.kind == _NONE] = 0.0
            lost = u < thresh
        else:
            lost = np.zeros(n, dtype=bool)
        self.seq = seq
        if self._h_delay is not None:  # None: no jittered link
            delay = self.latency + self.jitter * uniforms_at(self._h_delay, seq)
        elif self._any_delay:
            delay = self.latency.copy()
        else:
            delay = np.zeros(n)
        return Decisions(lost=lost, delay=delay, bad=self.bad.copy() if self._any_ge else None)


def _code(loss: Loss) -> int:
    return {"bernoulli": _BERNOULLI, "gilbert-elliott": _GE}.get(loss.model, _NONE)


def ge_initial(key_init: int, s: np.ndarray, r: np.ndarray, p_gb: np.ndarray, p_bg: np.ndarray) -> np.ndarray:
    """State at sequence number 0: drawn from the chain's stationary distribution."""
    total = p_gb + p_bg
    pi_bad = np.divide(p_gb, total, out=np.zeros_like(np.asarray(p_gb, dtype=float)), where=total > 0)
    return uniforms(key_init, s, r) < pi_bad


def ge_step(key_step: int, s: np.ndarray, r: np.ndarray, n: int, bad: np.ndarray,
            p_gb: np.ndarray, p_bg: np.ndarray) -> np.ndarray:
    """State at sequence number ``n`` from the state at n − 1."""
    u = uniforms(key_step, s, r, n)
    return np.where(bad, u >= p_bg, u < p_gb)


def ge_state(seed: int, purpose: str, sender: int, receiver: int, seq: int, loss: Loss) -> bool:
    """The Gilbert–Elliott state (True: bad) of one link at ``seq``, recomputed from scratch."""
    k_init = derive_key(seed, "channel", purpose, "ge-init")
    k_step = derive_key(seed, "channel", purpose, "ge-step")
    s, r = np.array([sender]), np.array([receiver])
    pg, pb = np.array([loss.p_gb]), np.array([loss.p_bg])
    bad = ge_initial(k_init, s, r, pg, pb)
    for n in range(1, seq + 1):
        bad = ge_step(k_step, s, r, n, bad, pg, pb)
    return bool(bad[0])


def burst_lengths(lost: np.ndarray) -> list[int]:
    """Lengths of the runs of consecutive losses in a boolean sequence."""
    out: list[int] = []
    run = 0
    for x in np.asarray(lost, dtype=bool).tolist():
        if x:
            run += 1
        elif run:
            out.append(run)
            run = 0
    if run:
        out.append(run)
    return out


def expected_burst_length(loss: Loss) -> float:
    """Mean loss-burst length of a Gilbert–Elliott channel with loss_good = 0, loss_bad = 1."""
    return math.inf if loss.p_bg == 0.0 else 1.0 / loss.p_bg
