"""The beacons each robot hears at a tick, as the packed columns of its AgentTick.

The medium (:class:`diffmas.plant.radio.AirTick`) lists the tick's arrivals sorted by
(receiver, sender, seq).  :class:`HeardColumns` packs the whole list once — senders,
sequence numbers, stamps and positions, each one contiguous little-endian array — and
hands each receiver its slice of each: four byte slices per robot, no Python object per
beacon (the N² beacons of a tick at N robots are a few numpy operations).  The stamps
and positions are those the beacons were sent with (``Radio.stamp`` of their sequence
number), so a late beacon keeps its age.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from diffmas.bus.messages import SENDER, STAMP, pack_floats, pack_ids

Stamp = Callable[[int], tuple[float, np.ndarray]]
"""seq → (t, (N, 2) positions) the beacons of that sequence number carry (``Radio.stamp``)."""

_ID, _FLOAT = SENDER.itemsize, STAMP.itemsize
"""Bytes per packed id and per packed float."""


class HeardColumns:
    """One tick's arrivals packed for every receiver.

    ``receiver``, ``sender``, ``seq``: (A,) the arrivals sorted by receiver (as
    :class:`diffmas.plant.radio.AirTick` holds them); ``stamp``: their stamps by sequence number."""

    def __init__(self, n: int, receiver: np.ndarray, sender: np.ndarray, seq: np.ndarray, stamp: Stamp) -> None:
        """``n``: the number of robots (receivers are 0 … n − 1)."""
        self._bounds = np.searchsorted(receiver, np.arange(n + 1)).tolist()
        if not len(seq) or seq[0] == seq[-1] == seq.min() == seq.max():
            # One sequence number (no latency): one stamp for all, positions picked by sender.
            t_q, p_q = stamp(int(seq[0])) if len(seq) else (0.0, np.zeros((0, 2)))
            t, pos = np.full(len(seq), t_q), p_q[sender]
        else:
            t, pos = np.empty(len(seq)), np.empty((len(seq), 2))
            for q in np.unique(seq).tolist():
                at = seq == q
                t_q, p_q = stamp(q)
                t[at] = t_q
                pos[at] = p_q[sender[at]]
        self._senders, self._seqs, self._stamps, self._where = (pack_ids(sender), pack_ids(seq), pack_floats(t),
                                                                pack_floats(pos))

    def of(self, receiver: int) -> tuple[bytes, bytes, bytes, bytes]:
        """(senders, seqs, stamps, positions) packed: the beacons ``receiver`` hears."""
        lo, hi = self._bounds[receiver], self._bounds[receiver + 1]
        # Once per robot per tick: four slices written out rather than a generator.
        i, j, s, e = lo * _ID, hi * _ID, lo * _FLOAT, hi * _FLOAT
        return self._senders[i:j], self._seqs[i:j], self._stamps[s:e], self._where[2 * s:2 * e]
