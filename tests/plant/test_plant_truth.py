"""plant.truth: the true diagram (screened, equal to the rule on every sensor) and cell errors."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.grid import Grid
from diffmas.plant.truth import cell_error, cell_errors, unpack_cell, unpack_cells
from diffmas.world.voronoi import TIE_TOL, nearest_owner

SENSORS = Grid(30).nodes


def rule_owner(sensors: np.ndarray, positions: np.ndarray, live: list[int]) -> np.ndarray:
    """The rule written out sensor by sensor: the lowest live id within TIE_TOL of the nearest."""
    out = np.full(len(sensors), -1, dtype=np.int64)
    ids = sorted(live)
    for j, (sx, sy) in enumerate(sensors.tolist()):
        d = [(sx - positions[i][0]) ** 2 + (sy - positions[i][1]) ** 2 for i in ids]
        if d:
            best = min(d) + TIE_TOL
            out[j] = next(i for i, di in zip(ids, d) if di <= best)
    return out


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 90), st.integers(0, 2**32 - 1), st.data())
def test_nearest_owner_is_the_rule_for_random_robots_and_live_subsets(n, seed, data):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 2))
    if n > 3:
        pos[1] = pos[0]  # two robots on one spot: the lower id owns it all
    live = sorted(data.draw(st.sets(st.integers(0, n - 1), min_size=1)))
    assert np.array_equal(nearest_owner(SENSORS, pos, live), rule_owner(SENSORS, pos.tolist(), live))


@settings(max_examples=25, deadline=None)
@given(st.sampled_from([3, 4, 5, 6, 9, 10]), st.integers(0, 2**32 - 1))
def test_nearest_owner_keeps_lattice_ties_to_the_lower_id(lattice, seed):
    """Robots on a lattice put many sensors exactly on bisectors (in exact arithmetic):
    those are what the screen must leave to the rule."""
    r = (np.arange(lattice) + 0.5) / lattice
    x, y = np.meshgrid(r, r, indexing="ij")
    pos = np.column_stack([x.ravel(), y.ravel()])
    live = sorted(np.random.default_rng(seed).permutation(len(pos))[: max(2, len(pos) - 3)].tolist())
    owner = nearest_owner(SENSORS, pos, live)
    assert np.array_equal(owner, rule_owner(SENSORS, pos.tolist(), live))
    assert set(owner.tolist()) <= set(live)


def numpy_rule(sensors: np.ndarray, positions: np.ndarray, live: list[int]) -> np.ndarray:
    """The rule over the whole (N, M) array at once (what NaN positions make of it)."""
    ids = np.array(sorted(live))
    d = ((sensors[None, :, :] - positions[ids][:, None, :]) ** 2).sum(axis=2)
    return ids[np.argmax(d <= d.min(axis=0) + TIE_TOL, axis=0)]


def test_nearest_owner_edge_cases():
    pos = np.array([[0.2, 0.2], [0.8, 0.8], [np.nan, 0.5]])
    assert (nearest_owner(SENSORS, pos, []) == -1).all()
    assert (nearest_owner(SENSORS, pos, [1]) == 1).all()
    # Non-finite positions: whatever the rule makes of them, few robots or many.
    many = np.vstack([pos, np.random.default_rng(0).random((40, 2))])
    for p, live in ((pos, [0, 2]), (pos, [0, 1, 2]), (many, list(range(43)))):
        assert np.array_equal(nearest_owner(SENSORS, p, live), numpy_rule(SENSORS, p, live))
    big = np.tile(np.array([[0.3, 0.3], [0.7, 0.6]]), (60, 1)) + np.arange(120)[:, None] * 1e-3
    assert np.array_equal(nearest_owner(SENSORS, big, range(120)), rule_owner(SENSORS, big.tolist(), list(range(120))))


def test_unpack_cell_and_error_and_their_batched_forms():
    m = len(SENSORS)
    rng = np.random.default_rng(3)
    pos = rng.random((20, 2))
    owner = nearest_owner(SENSORS, pos, list(range(20)))
    masks = [(owner == i) ^ (rng.random(m) < 0.05 * (i % 3)) for i in range(20)]
    cells = [np.packbits(mk).tobytes() for mk in masks]
    cells[4] = b"\x00"  # not a packed mask of m sensors
    for mk, bits in zip(masks, cells):
        got = unpack_cell(bits, m)
        assert got is None if bits == b"\x00" else (got.dtype == bool and np.array_equal(got, mk))
    believed, valid = unpack_cells(cells, m)
    assert valid.tolist() == [i != 4 for i in range(20)]
    agents = np.flatnonzero(valid)
    assert believed.shape == (19, m) and np.array_equal(believed, np.array([masks[i] for i in agents]))
    area = 1.0 / 900
    errs = cell_errors(believed, owner, agents, area)
    assert errs.tolist() == [cell_error(masks[i], owner, int(i), area) for i in agents]
    assert errs[0] == 0.0 and errs[2] > 0.0  # agent 0's belief is its true cell; agent 2's is not
