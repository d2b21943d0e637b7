"""The beacon arrays the plant splices into state messages are what encoding the
Beacon messages themselves gives, byte for byte, on the fast path (everyone hears
every beacon of the tick but its own) and off it (loss, latency, range)."""

from __future__ import annotations

import msgspec
import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bus.messages import Beacon
from plant.beacons import BeaconArrays


def _stamp_table(n: int, ticks: int, seed: int) -> dict[int, tuple[float, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return {q: (0.2 * q, rng.uniform(0, 1, size=(n, 2))) for q in range(ticks)}


def _expected(stamps, senders, seqs) -> bytes:
    return msgspec.json.encode([Beacon(agent=int(s), seq=int(q), t=stamps[q][0],
                                      position=(float(stamps[q][1][s, 0]), float(stamps[q][1][s, 1])))
                               for s, q in zip(senders, seqs)])


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 12), seed=st.integers(0, 2**16), data=st.data())
@example(n=1, seed=0, data=None)
def test_spliced_arrays_equal_the_encoded_beacons(n, seed, data):
    tick = 3
    stamps = _stamp_table(n, tick + 1, seed)
    rng = np.random.default_rng(seed)
    transmitted = rng.random(n) < (0.8 if data is not None else 1.0)
    arrays = BeaconArrays(tick, transmitted, stamps.__getitem__)
    tx = np.flatnonzero(transmitted)
    for i in range(n):
        everyone = tx[tx != i]
        shapes = [(everyone, np.full(len(everyone), tick))]  # the fast path
        if data is not None:
            keep = data.draw(st.lists(st.booleans(), min_size=len(everyone), max_size=len(everyone)))
            lossy = everyone[np.array(keep, dtype=bool)] if len(everyone) else everyone
            late = np.array(data.draw(st.lists(st.integers(0, tick), min_size=len(lossy), max_size=len(lossy))),
                            dtype=np.int64)
            shapes += [(lossy, np.full(len(lossy), tick)), (lossy, late)]
        for senders, seqs in shapes:
            got = msgspec.json.encode(arrays.heard(i, senders, seqs))
            assert got == _expected(stamps, senders.tolist(), seqs.tolist())
