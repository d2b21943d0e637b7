"""The packed beacon columns the plant puts in each robot's AgentTick hold, receiver by
receiver and in order, exactly the beacons the medium handed it — sender, sequence number,
and the stamp and position of that sequence number — bit for bit, whatever the mix of
sequence numbers (loss and latency) and receivers (range, blackouts)."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from diffmas.bus import codec
from diffmas.bus.messages import AgentTick
from diffmas.plant.beacons import HeardColumns


def _stamp_table(n: int, ticks: int, seed: int) -> dict[int, tuple[float, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return {q: (0.2 * q + 0.1 / 3, rng.uniform(0, 1, size=(n, 2))) for q in range(ticks)}


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 12), seed=st.integers(0, 2**16), lossy=st.booleans(), late=st.booleans())
@example(n=1, seed=0, lossy=False, late=False)
def test_each_receiver_gets_its_beacons_packed(n, seed, lossy, late):
    tick = 3
    stamps = _stamp_table(n, tick + 1, seed)
    rng = np.random.default_rng(seed)
    # The arrivals as Radio.step lists them: sorted by (receiver, sender, seq).
    rows = [(r, s, q) for r in range(n) for s in range(n) if s != r
            for q in (rng.integers(0, tick + 1, size=2).tolist() if late else [tick])
            if not lossy or rng.random() < 0.6]
    rows = sorted(set(rows))
    receiver, sender, seq = (np.array([row[k] for row in rows], dtype=np.int64) for k in range(3))
    cols = HeardColumns(n, receiver, sender, seq, stamps.__getitem__)
    for i in range(n):
        mine = [(s, q) for r, s, q in rows if r == i]
        f, q, t, p = cols.of(i)
        msg = codec.decode(AgentTick, codec.encode(AgentTick(
            tick=tick, t=0.6, agent=i, position=(0.5, 0.5), velocity=(0.0, 0.0), sensors=b"", heard_from=f,
            heard_seq=q, heard_t=t, heard_position=p)))
        b = msg.heard()
        assert list(zip(b.agent.tolist(), b.seq.tolist())) == mine
        want_t = np.array([stamps[q][0] for _, q in mine], dtype=float)
        want_p = np.array([stamps[q][1][s] for s, q in mine], dtype=float).reshape(-1, 2)
        assert b.t.tobytes() == want_t.tobytes() and b.position.tobytes() == want_p.tobytes()
