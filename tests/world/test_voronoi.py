"""world.voronoi: discrete Voronoi cells over the sensor mesh, ties to the lower id."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.grid import Grid
from diffmas.world.voronoi import TIE_TOL, Mesh, assign_all, cell_indices, discrete_cell


def exact_owner(intervals: int, lattice: int, cells: list[tuple[int, int]], ids: list[int]) -> np.ndarray:
    """Owner id of every sensor, in exact integer arithmetic (coordinates scaled by n*L).

    Sensors at (i/n, j/n), robots at (a/L, b/L); ties go to the lower id.
    """
    n, L = intervals, lattice
    r = np.arange(1, n) * L
    sx, sy = np.meshgrid(r, r, indexing="ij")
    sx, sy = sx.ravel().astype(np.int64), sy.ravel().astype(np.int64)
    best_d = np.full(sx.shape, np.iinfo(np.int64).max)
    best_id = np.full(sx.shape, -1)
    for (a, b), rid in sorted(zip(cells, ids), key=lambda t: t[1]):  # ascending id: strict < keeps the lower
        d = (sx - a * n) ** 2 + (sy - b * n) ** 2
        take = d < best_d
        best_d = np.where(take, d, best_d)
        best_id = np.where(take, rid, best_id)
    return best_id


@st.composite
def lattice_layouts(draw):
    intervals = draw(st.sampled_from([6, 10, 12, 30]))
    L = draw(st.sampled_from([2, 3, 4, 6, 10]))
    k = draw(st.integers(1, 20))
    cells = draw(st.lists(st.tuples(st.integers(0, L), st.integers(0, L)), min_size=k, max_size=k))  # duplicates allowed
    ids = sorted(draw(st.sets(st.integers(0, 1000), min_size=k, max_size=k)))
    perm = draw(st.permutations(range(k)))
    return intervals, L, cells, ids, list(perm)


@settings(max_examples=60, deadline=None)
@given(lattice_layouts())
def test_discrete_cell_matches_global_assignment_with_ties(layout):
    intervals, L, cells, ids, perm = layout
    sensors = Grid(intervals).nodes
    pos = np.array(cells, dtype=float) / L
    owner = exact_owner(intervals, L, cells, ids)
    # assign_all indexes robots by position in the list; ids are sorted, so index order = id order.
    glob = assign_all(sensors, pos)
    assert np.array_equal(np.array(ids)[glob], owner)
    total = np.zeros(len(sensors), dtype=int)
    for me_idx, me in enumerate(ids):
        others = [q for q in perm if q != me_idx]
        mask = discrete_cell(sensors, me, pos[me_idx], np.array(ids)[others], pos[others])
        assert mask.dtype == bool and mask.shape == (len(sensors),)
        assert np.array_equal(mask, owner == me), me
        total += mask
    assert (total == 1).all()  # the cells partition the sensors


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1))
def test_discrete_cell_matches_assign_all_random_positions(k, seed):
    rng = np.random.default_rng(seed)
    sensors = Grid(30).nodes
    pos = rng.random((k, 2))
    glob = assign_all(sensors, pos)
    total = np.zeros(len(sensors), dtype=int)
    for me in range(k):
        others = np.array([j for j in range(k) if j != me], dtype=np.int64)
        mask = discrete_cell(sensors, me, pos[me], others, pos[others])
        assert np.array_equal(mask, glob == me)
        total += mask
    assert (total == 1).all()


def test_symmetric_tie_goes_to_the_lower_id():
    sensors = Grid(30).nodes
    left, right = np.array([1 / 3, 0.5]), np.array([2 / 3, 0.5])
    column = np.isclose(sensors[:, 0], 0.5)  # equidistant in exact arithmetic
    assert column.sum() == 29
    for low_pos, high_pos in ((left, right), (right, left)):
        low = discrete_cell(sensors, 0, low_pos, np.array([1]), high_pos[None])
        high = discrete_cell(sensors, 1, high_pos, np.array([0]), low_pos[None])
        assert low[column].all() and not high[column].any()
        assert (low ^ high).all()
        assert low.sum() == 15 * 29 and high.sum() == 14 * 29


def test_colocated_robots_lower_id_takes_all():
    sensors = Grid(10).nodes
    p = np.array([0.4, 0.4])
    assert discrete_cell(sensors, 3, p, np.array([5]), p[None]).all()
    assert not discrete_cell(sensors, 5, p, np.array([3]), p[None]).any()


def test_no_neighbours_owns_everything():
    sensors = Grid(30).nodes
    for ids, positions in (([], np.zeros((0, 2))), (np.array([], dtype=int), [])):
        mask = discrete_cell(sensors, 0, np.array([0.9, 0.1]), ids, positions)
        assert mask.all() and mask.shape == (841,)
    assert (assign_all(sensors, np.array([[0.2, 0.2]])) == 0).all()


def test_far_robots_beyond_the_first_eight_still_count():
    """The neighbour search grows past the 8 nearest when the cell is large."""
    sensors = Grid(30).nodes
    me = np.array([0.5, 0.5])
    # 8 robots huddled close to me on one side, one far robot on the other side.
    near = np.array([[0.52 + 0.005 * i, 0.5] for i in range(8)])
    far = np.array([[0.05, 0.05]])
    positions = np.vstack([near, far])
    ids = np.arange(1, 10)
    mask = discrete_cell(sensors, 0, me, ids, positions)
    glob = assign_all(sensors, np.vstack([me[None], positions]))
    assert np.array_equal(mask, glob == 0)
    assert (glob == 9).any()  # the far robot does own something in the corner


def _rule_everywhere(sensors: np.ndarray, me: int, p: np.ndarray, ids: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """The rule on every sensor against every neighbour, with no screen and no search."""
    d_me = ((sensors - p) ** 2).sum(axis=1)
    d = ((sensors[None, :, :] - pos[:, None, :]) ** 2).sum(axis=2)
    best = np.minimum(d_me, d.min(axis=0)) + TIE_TOL
    mask = d_me <= best
    lower = ids < me
    if lower.any():
        mask &= d[lower].min(axis=0) > best
    return mask


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**32 - 1), st.sampled_from([0.0, 1e-13, 1e-10, 1e-6]))
def test_screened_cell_is_the_rule_near_bisectors(lattice, seed, jitter):
    """Robots on a lattice, nudged by less than, about and more than the screen's slack:
    sensors on or near bisectors are settled by the rule, the rest by the screen, and the
    cell is the rule's on every sensor (ids shuffled so lower ids fall anywhere)."""
    rng = np.random.default_rng(seed)
    sensors = Grid(30).nodes
    r = (np.arange(lattice) + 0.5) / lattice
    x, y = np.meshgrid(r, r, indexing="ij")
    pos = np.column_stack([x.ravel(), y.ravel()]) + rng.uniform(-jitter, jitter, (lattice * lattice, 2))
    ids = rng.permutation(len(pos))
    for me_idx in rng.choice(len(pos), size=min(6, len(pos)), replace=False):
        others = np.array([j for j in range(len(pos)) if j != me_idx])
        got = discrete_cell(sensors, int(ids[me_idx]), pos[me_idx], ids[others], pos[others])
        assert np.array_equal(got, _rule_everywhere(sensors, int(ids[me_idx]), pos[me_idx], ids[others], pos[others]))
        # A kept Mesh of the sensors gives the same cell, indices and radius, bit for bit.
        cell, idx, reach = cell_indices(Mesh.of(sensors), int(ids[me_idx]), pos[me_idx], ids[others], pos[others])
        want = cell_indices(sensors, int(ids[me_idx]), pos[me_idx], ids[others], pos[others])
        assert np.array_equal(cell, want[0]) and np.array_equal(idx, want[1]) and reach == want[2]


def test_non_finite_inputs_give_what_the_rule_gives():
    sensors = Grid(10).nodes
    p = np.array([0.4, 0.4])
    for pos in (np.array([[np.nan, 0.5], [0.6, 0.6]]), np.array([[np.inf, 0.5], [0.6, 0.6]]),
                np.array([[0.45, 0.4], [1e200, -1e200]])):
        ids = np.array([0, 2])
        assert np.array_equal(discrete_cell(sensors, 1, p, ids, pos), _rule_everywhere(sensors, 1, p, ids, pos))
    odd = sensors.copy()
    odd[3] = (np.nan, 0.5)
    odd[5] = (np.inf, 0.5)
    pos = np.array([[0.45, 0.4], [0.2, 0.7]])
    for me in (0, 1, 3):
        assert np.array_equal(discrete_cell(odd, me, p, np.array([1, 2]) if me != 1 else np.array([0, 2]), pos),
                              _rule_everywhere(odd, me, p, np.array([1, 2]) if me != 1 else np.array([0, 2]), pos))
