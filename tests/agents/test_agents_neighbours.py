"""agents.neighbours and the certification of world.voronoi: stale knowledge, the
incremental neighbour search, and the certification condition against a global diagram."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffmas.agents.control import ControlParams
from diffmas.agents.neighbours import Heard, Knowledge, SeekParams, seek, within
from diffmas.plant.grid import Grid
from diffmas.world.polygon import polygon_area, polygon_cell
from diffmas.world.voronoi import (
    TIE_TOL,
    assign_all,
    cell_certificate,
    certifiable_reach,
    certificate_radius,
    discrete_cell,
)
from tests.agents.builtin import control_tick

SENSORS = Grid(30).nodes
SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --- knowledge ------------------------------------------------------------------------------


def test_knowledge_keeps_the_newest_and_ages_it():
    k = Knowledge()
    assert k.hear(3, 5, 1.0, (0.1, 0.2))
    assert not k.hear(3, 4, 0.8, (0.9, 0.9))  # late, older beacon: ignored
    assert not k.hear(3, 5, 1.0, (0.9, 0.9))  # a repeat
    assert k.hear(1, 6, 1.2, (0.5, 0.5))
    ids, pos = k.arrays()
    assert ids.tolist() == [1, 3] and pos.tolist() == [[0.5, 0.5], [0.1, 0.2]]
    assert k.ages(1.4) == pytest.approx({1: 0.2, 3: 0.4})
    assert k.seqs() == ((1, 3), (6, 5))


def test_knowledge_expires():
    k = Knowledge()
    k.hear(1, 0, 0.4, (0.1, 0.1))
    k.hear(2, 3, 1.0, (0.2, 0.2))
    assert k.expire(1.4, 1.0) == []          # 1.0 s old exactly: kept
    assert k.expire(1.6, 1.0) == [1]         # 1.2 s old: forgotten
    assert sorted(k.where) == [2]
    assert k.expire(100.0, None) == []       # no expiry: never forgotten
    ids, pos = Knowledge().arrays()
    assert ids.shape == (0,) and pos.shape == (0, 2)


beacon_batches = st.lists(st.lists(st.tuples(st.integers(0, 12), st.integers(0, 6), st.floats(0, 1), st.floats(0, 1)),
                                   max_size=12), max_size=5)


@SETTINGS
@given(beacon_batches)
def test_hear_many_is_hear_in_order(batches):
    """The batch equals taking its beacons one by one (a plain dict as the reference)."""
    ref: dict[int, tuple[int, float, tuple[float, float]]] = {}
    many = Knowledge()
    for batch in batches:
        changed = set()
        for a, q, x, y in batch:
            if a not in ref or ref[a][0] < q:
                ref[a] = (q, 0.1 * q, (x, y))
                changed.add(a)
        got = many.hear_many([b[0] for b in batch], [b[1] for b in batch], [0.1 * b[1] for b in batch],
                             [(b[2], b[3]) for b in batch])
        assert sorted(batch[k][0] for k in np.flatnonzero(got)) == sorted(changed)
        assert many.where == {a: Heard(p, q, t) for a, (q, t, p) in sorted(ref.items())}



@SETTINGS
@given(st.lists(st.sampled_from([0, 1, 2]), min_size=1, max_size=8), beacon_batches, st.integers(0, 12))
def test_take_is_hear_many_of_the_others(pick, batches, me):
    """Packed columns, repeated or changing from tick to tick (the sender cache), some
    from the robot itself: what is kept is hear_many of the beacons from the others."""
    ref, packed = Knowledge(), Knowledge()
    batches = batches or [[]]
    for tick, k in enumerate(pick):
        batch = batches[k % len(batches)]
        senders = np.array([b[0] for b in batch], dtype=np.uint32)
        seqs = np.array([b[1] + tick for b in batch], dtype=np.uint32)
        ts = 0.1 * seqs.astype(float)
        where = np.array([(b[2], b[3]) for b in batch], dtype=float).reshape(-1, 2)
        others = senders != me
        ref.hear_many(senders[others].tolist(), seqs[others].tolist(), ts[others].tolist(),
                      [tuple(p) for p in where[others].tolist()])
        assert packed.take(senders, seqs, ts, where, me) == int(others.sum())
        assert packed.where == ref.where
        assert packed.seqs() == ref.seqs()


# --- the certification condition against the global diagram ---------------------------------

layouts = st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=25)


@SETTINGS
@given(layouts, st.data())
def test_certified_cell_equals_the_global_voronoi_cell(points, data):
    pos = np.array(points, dtype=float)
    me = data.draw(st.integers(0, len(pos) - 1))
    radius = data.draw(st.floats(0.0, 1.5))
    owner = assign_all(SENSORS, pos)
    others = np.array([i for i in range(len(pos)) if i != me], dtype=np.int64)
    d = np.hypot(*(pos[others] - pos[me]).T) if len(others) else np.zeros(0)
    near = others[d <= radius]
    cell = discrete_cell(SENSORS, me, pos[me], near, pos[near])
    if radius >= cell_certificate(SENSORS, pos[me], cell):
        # Certified: the neighbours within the radius give the exact cell.
        assert np.array_equal(cell, owner == me)
    # Whatever the radius, the points within the certifiable reach are decided right.
    sure = within(SENSORS, pos[me], certifiable_reach(radius))
    assert np.array_equal(cell & sure, (owner == me) & sure)


@SETTINGS
@given(layouts, st.data())
def test_search_gives_the_global_cell_or_what_it_can_certify(points, data):
    pos = np.array(points, dtype=float)
    me = data.draw(st.integers(0, len(pos) - 1))
    start = data.draw(st.floats(0.01, 0.5))
    step = data.draw(st.floats(0.01, 0.3))
    limit = data.draw(st.one_of(st.none(), st.floats(0.05, 1.6)))
    params = ControlParams(spray_gain=1.0)
    others = np.array([i for i in range(len(pos)) if i != me], dtype=np.int64)
    readings = np.ones(len(SENSORS))
    dec = control_tick(params, SENSORS, readings, me, pos[me], np.zeros(2), others, pos[others],
                       SeekParams(start, step, limit)).action
    truth = assign_all(SENSORS, pos) == me
    # the radius is on the search's grid (or the limit)
    k = (dec.radius - start) / step
    assert abs(k - round(k)) < 1e-6 or (limit is not None and dec.radius == limit)
    if dec.certified:
        assert np.array_equal(dec.cell, truth)
        assert dec.radius >= cell_certificate(SENSORS, pos[me], dec.cell)
    else:
        assert limit is not None and dec.radius == limit
        assert np.array_equal(dec.cell, truth & within(SENSORS, pos[me], certifiable_reach(limit)))


def naive_search(dist, start, step, limit, cert):
    """Reference: evaluate every radius start + k step."""
    for k in range(100_000):
        r = start + k * step
        capped = limit is not None and r >= limit
        r = limit if capped else r
        if r >= cert(dist <= r):
            return r, True
        if capped:
            return r, False
    raise AssertionError


@SETTINGS
@given(layouts, st.data())
def test_search_stops_at_the_first_certified_radius(points, data):
    pos = np.array(points, dtype=float)
    start = data.draw(st.floats(0.02, 0.3))
    step = data.draw(st.floats(0.02, 0.2))
    limit = data.draw(st.one_of(st.none(), st.floats(0.1, 1.6)))
    others = np.arange(1, len(pos))
    dist = np.hypot(*(pos[others] - pos[0]).T) if len(others) else np.zeros(0)

    def cert(sel):
        return cell_certificate(SENSORS, pos[0], discrete_cell(SENSORS, 0, pos[0], others[sel], pos[others][sel]))

    got = seek(dist, SeekParams(start, step, limit), cert)
    assert (got.radius, got.certified) == pytest.approx(naive_search(dist, start, step, limit, cert))
    assert got.cells <= len(others) + 1


def test_certificate_radius_is_twice_the_reach_plus_the_tie_band():
    assert certificate_radius(0.1) == pytest.approx(0.2, abs=1e-10)
    assert certificate_radius(0.0) == pytest.approx(math.sqrt(TIE_TOL))
    for r in (1e-3, 0.05, 0.3, 1.0):
        assert certifiable_reach(certificate_radius(r)) == pytest.approx(r, abs=1e-12)
    assert cell_certificate(SENSORS, np.array([0.5, 0.5]), np.zeros(len(SENSORS), dtype=bool)) == 0.0


# --- behaviour with no neighbours -------------------------------------------------------------


def test_alone_in_broadcast_the_cell_is_all_of_omega():
    d = control_tick(ControlParams(spray_gain=1.0), SENSORS, np.ones(len(SENSORS)), 0, np.array([0.2, 0.3]),
                     np.zeros(2), np.zeros(0, dtype=np.int64), np.zeros((0, 2)), SeekParams(0.1, 0.05, None)).action
    assert d.certified and d.cell.all() and d.cell_size == len(SENSORS)
    assert d.radius >= cell_certificate(SENSORS, np.array([0.2, 0.3]), d.cell)


def test_alone_with_a_limited_radio_the_cell_is_what_it_can_certify():
    p = np.array([0.5, 0.5])
    readings = np.zeros(len(SENSORS))
    readings[assign_all(SENSORS, np.array([[0.9, 0.9], [0.1, 0.1]])) == 0] = 1.0  # mass far away only
    applied = control_tick(ControlParams(spray_gain=1.0), SENSORS, readings, 0, p, np.zeros(2),
                           np.zeros(0, dtype=np.int64), np.zeros((0, 2)), SeekParams(0.1, 0.05, 0.3))
    d = applied.action
    assert not d.certified and d.radius == 0.3
    assert np.array_equal(d.cell, within(SENSORS, p, certifiable_reach(0.3)))
    assert 0 < d.cell_size < 100
    # the mass in its certified disk pulls it; with none it holds still (target = itself)
    assert np.isfinite(applied.accel).all()


def test_polygon_mode_search_matches_the_global_polygon_when_certified():
    rng = np.random.default_rng(4)
    for _ in range(20):
        pos = rng.random((12, 2))
        others = np.arange(1, 12)
        params = ControlParams(spray_gain=1.0, cell="polygon")
        d = control_tick(params, SENSORS, np.ones(len(SENSORS)), 0, pos[0], np.zeros(2), others, pos[others],
                         SeekParams(0.05, 0.05, None)).action
        full = control_tick(params, SENSORS, np.ones(len(SENSORS)), 0, pos[0], np.zeros(2), others,
                            pos[others]).action
        assert d.certified
        assert d.target == pytest.approx(full.target, abs=1e-12)
        assert polygon_area(polygon_cell(pos[0], pos[others])) > 0


def test_broadcast_decision_is_unchanged_by_a_certified_search():
    rng = np.random.default_rng(7)
    readings = rng.random(len(SENSORS))
    for _ in range(20):
        pos = rng.random((9, 2))
        others = np.arange(1, 9)
        a = control_tick(ControlParams(spray_gain=3.0), SENSORS, readings, 0, pos[0], np.zeros(2), others, pos[others])
        b = control_tick(ControlParams(spray_gain=3.0), SENSORS, readings, 0, pos[0], np.zeros(2), others,
                         pos[others], SeekParams(0.1, 0.05, None))
        assert b.action.certified and a.action.certified
        assert (a.accel, a.spray, a.action.target, a.action.cell_size) == (b.accel, b.spray, b.action.target,
                                                                           b.action.cell_size)
        # the neighbours the cell was built from: all known in broadcast, those within the radius otherwise
        dist = np.hypot(*(pos[others] - pos[0]).T)
        used_a, used_b = len(others), int((dist <= b.action.radius).sum())
        assert b.action.radius >= a.action.radius - 1e-12 and used_b <= used_a
