"""The radio's report from a recording's ``diag/comm`` messages (pure; no plotting).

Each :class:`diffmas.bus.messages.CommDiag` holds what the medium did at one tick (per-link
offered / delivered / dropped counts of that tick, only the active links; the words are
defined in :mod:`diffmas.plant.radio`) and what each agent knew (its neighbours with their ages,
its search radius, certification and cell error).  :func:`comm_report` folds a sequence of them into

- the per-link matrices over the run (sender × receiver): ``offered``, ``delivered``,
  ``dropped`` and ``delivery_ratio`` = delivered / offered (NaN for a link never offered);
- the totals and ``drop_ratio`` = dropped / (delivered + dropped) — the same definition
  as ``metrics.json`` ``comm.drop_ratio``;
- per-tick series: neighbour-knowledge age (``age_mean`` over every (agent, neighbour)
  pair of the tick, ``age_max`` over them; NaN when nobody knew a neighbour), the
  ``certification_rate`` (fraction of the tick's agents whose cell was certified), and
  ``cell_error_mean`` / ``cell_error_max`` over the tick's agents, and ``covered``.

A recording without ``diag/comm`` (older, or ``comm.diagnostics = false``) gives None;
one made before the counters' renames is read too (:mod:`diffmas.recorder.legacy`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from diffmas.bus import codec
from diffmas.bus.messages import CommDiag, LinkCounts
from diffmas.recorder.legacy import upgrade


@dataclass
class CommReport:
    n: int
    offered: np.ndarray
    """(n, n) int: beacons offered on link sender (row) → receiver (column) over the run."""
    delivered: np.ndarray
    dropped: np.ndarray
    tick: list[int]
    t: list[float]
    age_mean: list[float]
    age_max: list[float]
    certification_rate: list[float]
    cell_error_mean: list[float]
    cell_error_max: list[float]
    covered: list[float]

    @property
    def delivery_ratio(self) -> np.ndarray:
        """(n, n) delivered / offered per link; NaN where nothing was offered (and the diagonal)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.offered > 0, self.delivered / np.maximum(self.offered, 1), np.nan)

    @property
    def totals(self) -> dict[str, int]:
        return {"offered": int(self.offered.sum()), "delivered": int(self.delivered.sum()),
                "dropped": int(self.dropped.sum())}

    @property
    def drop_ratio(self) -> float:
        d, x = int(self.delivered.sum()), int(self.dropped.sum())
        return x / (d + x) if d + x else 0.0

    def to_json(self) -> dict[str, Any]:
        """``comm.json``: the matrices (rows = sender, columns = receiver; null = never offered)
        and the per-tick series (null = undefined at that tick)."""
        def nul(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        ratio = self.delivery_ratio
        return {
            "n_agents": self.n,
            "ticks": len(self.tick),
            **self.totals,
            "drop_ratio": self.drop_ratio,
            "links": {
                "axes": ["sender", "receiver"],
                "offered": self.offered.tolist(),
                "delivered": self.delivered.tolist(),
                "dropped": self.dropped.tolist(),
                "delivery_ratio": [[nul(v) for v in row] for row in ratio.tolist()],
            },
            "series": {
                "tick": list(self.tick),
                "t": list(self.t),
                "age_mean": [nul(v) for v in self.age_mean],
                "age_max": [nul(v) for v in self.age_max],
                "certification_rate": [nul(v) for v in self.certification_rate],
                "cell_error_mean": [nul(v) for v in self.cell_error_mean],
                "cell_error_max": [nul(v) for v in self.cell_error_max],
                "covered": list(self.covered),
                "units": {"t": "s", "age": "s", "cell_error": "domain area (sensor-mesh measure)"},
            },
        }


def comm_report(diags: Iterable[CommDiag], n_agents: int | None = None) -> CommReport | None:
    """Fold the ``diag/comm`` messages (any order; sorted by tick) into a :class:`CommReport`.

    ``n_agents`` sizes the matrices (default: the largest agent id seen + 1).
    None when there are no messages.
    """
    msgs = sorted(diags, key=lambda d: d.tick)
    if not msgs:
        return None
    if n_agents:  # ids beyond the run's robots come from no node of it: leave them out
        msgs = [_within(d, n_agents) for d in msgs]
    ids = [0]
    for d in msgs:
        ids.extend(d.links.src)
        ids.extend(d.links.dst)
        ids.extend(a.agent for a in d.agents)
    n = max(n_agents or 0, max(ids) + 1)
    offered = np.zeros((n, n), np.int64)
    delivered = np.zeros((n, n), np.int64)
    dropped = np.zeros((n, n), np.int64)
    nan = float("nan")
    rep = CommReport(n, offered, delivered, dropped, [], [], [], [], [], [], [], [])
    for d in msgs:
        lk = d.links
        src, dst = np.asarray(lk.src, np.int64), np.asarray(lk.dst, np.int64)
        np.add.at(offered, (src, dst), np.asarray(lk.offered, np.int64))
        np.add.at(delivered, (src, dst), np.asarray(lk.delivered, np.int64))
        np.add.at(dropped, (src, dst), np.asarray(lk.dropped, np.int64))
        ages = [x for a in d.agents for x in a.ages]
        rep.tick.append(d.tick)
        rep.t.append(d.t)
        rep.age_mean.append(float(np.mean(ages)) if ages else nan)
        rep.age_max.append(float(np.max(ages)) if ages else nan)
        k = len(d.agents)
        rep.certification_rate.append(sum(a.certified for a in d.agents) / k if k else nan)
        errs = [a.cell_error for a in d.agents]
        rep.cell_error_mean.append(float(np.mean(errs)) if errs else nan)
        rep.cell_error_max.append(float(np.max(errs)) if errs else nan)
        rep.covered.append(d.covered)
    return rep


def recorded_comm(rec: Any, n_agents: int | None = None) -> CommReport | None:
    """The report of a :class:`diffmas.recorder.reader.Recording` (None: it holds no ``diag/comm``)."""
    topic = rec.keys.diag_comm
    if not rec.topic_channels(topic):
        return None
    return comm_report(_decoded(m.data for _ch, m in rec.messages({topic})), n_agents)


def _decoded(payloads: Iterable[bytes]) -> Iterator[CommDiag]:
    """The payloads that are CommDiag messages: anything else published on the key (a
    malformed message is recorded like any other) is skipped, as a node skips it."""
    for p in payloads:
        try:
            yield codec.decode(CommDiag, upgrade(CommDiag, p))
        except codec.MessageError:
            continue


def _within(d: CommDiag, n: int) -> CommDiag:
    lk = d.links
    keep = [k for k in range(min(len(lk.src), len(lk.dst), len(lk.offered), len(lk.delivered), len(lk.dropped)))
            if lk.src[k] < n and lk.dst[k] < n]
    if len(keep) == len(lk.src) and all(a.agent < n for a in d.agents):
        return d
    links = LinkCounts(src=tuple(lk.src[k] for k in keep), dst=tuple(lk.dst[k] for k in keep),
                       offered=tuple(lk.offered[k] for k in keep), delivered=tuple(lk.delivered[k] for k in keep),
                       dropped=tuple(lk.dropped[k] for k in keep))
    return msgspec.structs.replace(d, links=links, agents=tuple(a for a in d.agents if a.agent < n))
