"""The built-in law (agents.control.CvtController) as the node runs it, through agents.controller.act:
the held command, spray law and target (docs/model.md, Actuators)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.agents.centroid import weighted_centroid
from diffmas.agents.control import ControlParams
from diffmas.agents.controller import Applied
from diffmas.plant.grid import Grid
from diffmas.world.polygon import polygon_cell
from diffmas.world.voronoi import assign_all
from tests.agents.builtin import control_tick

SENSORS = Grid(30).nodes
M = SENSORS.shape[0]


def _layout(seed, k):
    rng = np.random.default_rng(seed)
    pos = rng.random((k, 2))
    vel = rng.normal(0, 0.2, (k, 2))
    readings = np.maximum(rng.normal(0.5, 1.0, M), 0.0)
    return pos, vel, readings


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 9), st.integers(0, 2**32 - 1), st.floats(0.5, 5.0), st.floats(0.0, 3.0), st.floats(1.0, 400.0))
def test_held_acceleration_spray_and_target(k, seed, kp, kv, gain):
    pos, vel, readings = _layout(seed, k)
    params = ControlParams(kp=kp, kv=kv, spray_gain=gain)
    owner = assign_all(SENSORS, pos)
    for me in range(k):
        others = np.array([j for j in range(k) if j != me], dtype=np.int64)
        d = control_tick(params, SENSORS, readings, me, pos[me], vel[me], others, pos[others])
        assert isinstance(d, Applied)
        cell = owner == me
        assert d.action.cell_size == int(cell.sum())
        w = readings[cell]
        if cell.any():
            assert d.spray == pytest.approx(gain * w.mean(), rel=1e-12)
        else:
            assert d.spray == 0.0
        c = (w @ SENSORS[cell]) / w.sum() if w.sum() > 0 else pos[me]
        assert d.action.target == pytest.approx(tuple(c), rel=1e-12, abs=1e-14)
        expect = kp * (c - pos[me]) - kv * vel[me]
        assert d.accel == pytest.approx(tuple(expect), rel=1e-12, abs=1e-13)
        assert all(type(v) is float for v in (*d.accel, *d.action.accel, *d.action.target, d.spray, d.action.spray))


def test_lone_robot_worked_example():
    readings = np.zeros(M)
    a, b = Grid(30).nearest(0.2, 0.8), Grid(30).nearest(0.6, 0.2)
    readings[a], readings[b] = 1.0, 3.0
    p, v = np.array([0.5, 0.5]), np.array([0.1, -0.2])
    d = control_tick(ControlParams(), SENSORS, readings, 0, p, v, np.array([], dtype=int), np.zeros((0, 2)))
    c = (1.0 * SENSORS[a] + 3.0 * SENSORS[b]) / 4.0
    assert d.action.target == pytest.approx(tuple(c))
    assert d.accel == pytest.approx(tuple(3.0 * (c - p) - 1.0 * v))
    assert d.spray == pytest.approx(320.0 * 4.0 / M)
    assert d.action.cell_size == M


def test_static_robot_has_zero_acceleration_but_same_spray():
    pos, vel, readings = _layout(3, 4)
    others = np.array([1, 2, 3])
    mobile = control_tick(ControlParams(spray_gain=81.0), SENSORS, readings, 0, pos[0], vel[0], others, pos[others])
    static = control_tick(ControlParams(spray_gain=81.0, mobile=False), SENSORS, readings, 0, pos[0], vel[0], others,
                          pos[others])
    assert static.accel == (0.0, 0.0)
    assert mobile.accel != (0.0, 0.0)
    assert static.spray == mobile.spray > 0
    assert static.action.cell_size == mobile.action.cell_size


def test_zero_mass_cell_targets_own_position():
    p, v = np.array([0.3, 0.7]), np.array([0.05, 0.02])
    for readings in (np.zeros(M), -np.ones(M)):
        d = control_tick(ControlParams(kp=3.0, kv=1.0), SENSORS, readings, 0, p, v, np.array([1]),
                         np.array([[0.8, 0.2]]))
        assert d.action.target == (0.3, 0.7)
        assert d.accel == pytest.approx((-0.05, -0.02))
        assert d.spray == 0.0  # the spray rate is never negative
        assert d.action.cell_size > 0


def test_empty_cell_sprays_nothing():
    p = np.array([0.4, 0.4])
    # Co-located with a lower id: every sensor ties and goes to robot 0.
    d = control_tick(ControlParams(), SENSORS, np.ones(M), 1, p, np.zeros(2), np.array([0]), p[None])
    assert d.action.cell_size == 0
    assert d.spray == 0.0
    assert d.action.target == (0.4, 0.4)
    assert d.accel == (0.0, 0.0)


def test_polygon_cell_model_target():
    pos, vel, readings = _layout(11, 3)
    others = np.array([1, 2])
    params = ControlParams(cell="polygon")
    d = control_tick(params, SENSORS, readings, 0, pos[0], vel[0], others, pos[others])
    c = weighted_centroid(polygon_cell(pos[0], pos[others]), readings, 30, fallback=pos[0])
    assert d.action.target == pytest.approx(tuple(c), rel=1e-12)
    assert d.accel == pytest.approx(tuple(3.0 * (c - pos[0]) - vel[0]), rel=1e-12, abs=1e-13)
    # the spray still follows the discrete cell
    disc = control_tick(ControlParams(), SENSORS, readings, 0, pos[0], vel[0], others, pos[others])
    assert d.spray == disc.spray and d.action.cell_size == disc.action.cell_size
    lone = control_tick(params, SENSORS, np.ones(M), 0, np.array([0.2, 0.2]), np.zeros(2), np.array([], dtype=int),
                        np.zeros((0, 2)))
    assert lone.action.target == pytest.approx((0.5, 0.5), abs=1e-12)
    empty = control_tick(params, SENSORS, np.zeros(M), 0, np.array([0.2, 0.3]), np.zeros(2), np.array([], dtype=int),
                         np.zeros((0, 2)))
    assert empty.action.target == (0.2, 0.3)
