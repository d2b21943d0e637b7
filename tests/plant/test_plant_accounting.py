"""The plant's whole-tick accounting (cells, errors, ages) equals the per-robot definitions."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.accounting import known_ages
from diffmas.plant.truth import cell_error, cell_errors, unpack_cell, unpack_cells


@settings(max_examples=200, deadline=None)
@given(m=st.integers(1, 40), seed=st.integers(0, 2**16), k=st.integers(0, 6))
def test_cells_and_their_errors_equal_the_per_robot_ones(m, seed, k):
    rng = np.random.default_rng(seed)
    masks = rng.random((k, m)) < 0.4
    packed = [np.packbits(row).tobytes() for row in masks]
    bad = rng.random(k) < 0.3  # some payloads are not cells: too short, too long, empty
    packed = [p + b"\x00" if b and len(p) else (p[:-1] if b else p) for p, b in zip(packed, bad)]
    owner = rng.integers(-1, k + 1, size=m)
    agents = np.arange(k, dtype=np.int64)
    cells, ok = unpack_cells(packed, m)
    one = [unpack_cell(p, m) for p in packed]
    assert ok.tolist() == [c is not None for c in one]
    want = [c for c in one if c is not None]
    assert cells.shape == (len(want), m) and all(np.array_equal(a, b) for a, b in zip(cells, want))
    errs = cell_errors(cells, owner, agents[ok], 0.25).tolist()
    assert errs == [cell_error(c, owner, int(a), 0.25) for c, a in zip(want, agents[ok].tolist())]


@settings(max_examples=200, deadline=None)
@given(tick=st.integers(0, 30), seqs=st.lists(st.lists(st.integers(0, 40), max_size=6), max_size=5),
       t=st.floats(0.0, 10.0))
def test_known_ages_equal_the_per_robot_ones(tick, seqs, t):
    times = np.cumsum(np.full(tick + 1, 0.2)) - 0.2
    flat = known_ages(seqs, times, tick, t)
    at = 0
    for one in seqs:
        s = np.asarray(one, dtype=np.int64)
        s = np.where((s >= 0) & (s <= tick), s, tick)
        want = np.maximum(t - times[s], 0.0)
        assert flat[at:at + len(one)].tolist() == want.tolist()
        assert float(flat[at:at + len(one)].sum()) == float(want.sum())
        at += len(one)
    assert at == len(flat)
