"""The beacons each robot hears, as the JSON array its state message carries.

Every beacon is encoded once (:class:`BeaconArrays`) and spliced into the state of
every robot that hears it.  In the common case — every beacon of this tick heard by
everyone but its sender (broadcast, no loss, no latency) — a robot's array is the
tick's one array of all beacons with its own cut out: two slices of one bytes object,
instead of N − 1 Python appends per robot (N² a tick, 6 480 at N = 81).  Either way
the bytes are those ``codec.encode`` writes for the tuple of Beacon messages.
"""

from __future__ import annotations

from collections.abc import Callable

import msgspec
import numpy as np

from bus import codec
from bus.messages import Beacon

Stamp = Callable[[int], tuple[float, np.ndarray]]
"""seq → (t, (N, 2) positions) the beacons of that sequence number carry (``Radio.stamp``)."""


class BeaconArrays:
    """The beacon arrays of one tick ``seq``, whose radios ``transmitted`` (N,) bool."""

    def __init__(self, seq: int, transmitted: np.ndarray, stamp: Stamp) -> None:
        self.seq, self.stamp = seq, stamp
        self._encoded: dict[tuple[int, int], bytes] = {}
        self._tx = np.flatnonzero(transmitted)
        self._index = {int(s): k for k, s in enumerate(self._tx.tolist())}
        self._all: bytes | None = None
        self._bounds: list[tuple[int, int]] = []

    def beacon(self, sender: int, seq: int) -> bytes:
        """The encoded beacon of ``sender`` with sequence number ``seq``."""
        bc = self._encoded.get((sender, seq))
        if bc is None:
            t_q, p_q = self.stamp(seq)
            bc = self._encoded[(sender, seq)] = codec.encode(
                Beacon(agent=sender, seq=seq, t=t_q, position=(float(p_q[sender, 0]), float(p_q[sender, 1]))))
        return bc

    def _everyone(self) -> bytes:
        """All of this tick's beacons, by sender, comma-separated (built once)."""
        if self._all is None:
            parts = [self.beacon(s, self.seq) for s in self._tx.tolist()]
            bounds, at = [], 0
            for p in parts:
                bounds.append((at, at + len(p)))
                at += len(p) + 1
            self._all, self._bounds = b",".join(parts), bounds
        return self._all

    def heard(self, receiver: int, senders: np.ndarray, seqs: np.ndarray) -> msgspec.Raw:
        """The JSON array of the beacons ``receiver`` hears: (K,) senders ascending, (K,) seqs."""
        k = self._index.get(receiver)
        n_others = len(self._tx) - (k is not None)
        if len(senders) == n_others and n_others > 0 and bool((seqs == self.seq).all()):
            # Heard at this tick ⊆ transmitted at this tick, minus itself: equal sizes, equal sets.
            body = self._everyone()
            if k is None:
                return msgspec.Raw(b"[" + body + b"]")
            lo, hi = self._bounds[k]
            cut = body[hi + 1:] if lo == 0 else body[:lo - 1] + body[hi:]
            return msgspec.Raw(b"[" + cut + b"]")
        return codec.encoded_array([self.beacon(s, q) for s, q in zip(senders.tolist(), seqs.tolist())])
