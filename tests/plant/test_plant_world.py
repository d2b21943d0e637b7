"""plant.world (PlantCore) and plant.bodies: sources, sprays, sensors, kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diffmas.plant.bodies import Bodies
from diffmas.plant.world import PlantCore, PlantParams, Source, steps_of

NO_ROBOTS = np.zeros((0, 2))


def test_neumann_rk4_mass_equals_the_source_integral():
    core = PlantCore(PlantParams(integrator="rk4", clip_negative=False), NO_ROBOTS)
    chunk = core.advance(500)  # 1 s
    t = np.array(chunk.t)
    assert np.allclose(t, 0.002 * np.arange(1, 501), rtol=0, atol=1e-12)
    exact = 20.0 * (1.0 - np.exp(-t))
    P = np.array(chunk.P)
    assert np.allclose(P, exact, rtol=1e-9, atol=0)
    assert core.field.rho.sum() == pytest.approx(20.0 * (1 - math.exp(-1.0)), rel=1e-9)
    assert core.sprayed == 0.0 and core.overdose() == 0.0


def test_neumann_euler_mass_is_the_left_riemann_sum():
    dt, n = 0.002, 300
    core = PlantCore(PlantParams(integrator="euler", clip_negative=False), NO_ROBOTS)
    core.advance(n)
    left = 20.0 * dt * (1 - math.exp(-n * dt)) / (1 - math.exp(-dt))
    assert core.field.rho.sum() == pytest.approx(left, rel=1e-12)


def test_dirichlet_leaks_mass():
    core = PlantCore(PlantParams(boundary="dirichlet", clip_negative=False), NO_ROBOTS)
    core.advance(500)
    assert 0 < core.field.rho.sum() < 20.0 * (1 - math.exp(-1.0)) * (1 - 1e-4)


def test_several_sources_add_and_source_lands_on_its_nearest_node():
    src = (Source(0.75, 0.35, 20.0, 1.0), Source(0.25, 0.5, 5.0, 0.0))
    core = PlantCore(PlantParams(sources=src, integrator="euler", diffusivity=0.0), NO_ROBOTS)
    core.advance(10)
    g = core.grid
    rho = core.field.rho.ravel()
    assert np.count_nonzero(rho) == 2
    assert rho[g.nearest(0.25, 0.5)] == pytest.approx(5.0 * 10 * 0.002, rel=1e-12)
    assert rho[(23 - 1) * 29 + (11 - 1)] > 0  # 0.75 -> node 23 (half up), 0.35 -> 11


@pytest.mark.parametrize("where", [(0.0, 0.5), (1.0, 0.5), (0.5, 0.01), (0.99, 0.5), (0.5, 1.0), (1 / 60 - 1e-9, 0.3)])
def test_source_on_a_boundary_node_does_nothing(where):
    core = PlantCore(PlantParams(sources=(Source(*where, 20.0, 1.0),)), NO_ROBOTS)
    core.advance(20)
    assert not core.field.rho.any()
    assert core.total_pollution() == 0.0


def _spraying(positions, sprays, **kw):
    params = PlantParams(sources=(), integrator="euler", clip_negative=False, **kw)
    core = PlantCore(params, np.array(positions, dtype=float))
    for i, s in enumerate(sprays):
        core.bodies.hold(i, (0.0, 0.0), s)
    return core


def test_two_robots_on_one_node_both_count():
    two = _spraying([(0.5, 0.5), (0.5 + 0.01, 0.5 - 0.01)], [1.0, 1.5], diffusivity=0.0)  # same node
    assert two.grid.nearest(*two.bodies.p[0]) == two.grid.nearest(*two.bodies.p[1])
    one = _spraying([(0.5, 0.5)], [2.5], diffusivity=0.0)
    two.advance(5)
    one.advance(5)
    k = two.grid.nearest(0.5, 0.5)
    assert two.field.rho.ravel()[k] == pytest.approx(-2.5 * 5 * 0.002, rel=1e-12)
    assert np.array_equal(two.field.rho, one.field.rho)
    assert two.sprayed == pytest.approx(2.5 * 5 * 0.002, rel=1e-12)
    assert two.overdose() == pytest.approx(2.5 * 5 * 0.002, rel=1e-12)


def test_spray_with_diffusion_conserves_negative_mass():
    core = _spraying([(0.3, 0.3), (0.3, 0.3), (0.7, 0.6)], [1.0, 2.0, 0.5])
    core.advance(100)
    assert core.field.rho.sum() == pytest.approx(-3.5 * 100 * 0.002, rel=1e-10)
    assert core.sprayed == pytest.approx(3.5 * 100 * 0.002, rel=1e-12)


def test_robot_on_a_boundary_node_or_not_spraying_does_nothing():
    core = _spraying([(0.0, 0.0), (0.5, 1.0), (0.5, 0.5)], [3.0, 3.0, 0.0])
    core.advance(10)
    assert not core.field.rho.any()


def _noisy(seed, std, clip=True):
    params = PlantParams(noise_std=std, seed=seed, clip_negative=clip)
    core = PlantCore(params, NO_ROBOTS)
    core.advance(50)
    return core


def test_sensor_noise_deterministic_per_seed():
    a, b, c = _noisy(1, 0.05), _noisy(1, 0.05), _noisy(2, 0.05)
    ra, rb, rc = a.readings(), b.readings(), c.readings()
    assert np.array_equal(ra, rb)
    assert not np.array_equal(ra, rc)
    assert np.array_equal(a.field.rho, c.field.rho)  # noise never touches the state
    assert a.total_pollution() == c.total_pollution()  # P is noise free
    assert not np.array_equal(ra, np.maximum(a.field.rho.ravel(), 0.0))
    assert (ra >= 0).all()
    # successive readings draw fresh noise
    assert not np.array_equal(a.readings(), ra)


def test_no_noise_means_exact_readings_whatever_the_seed():
    a, b = _noisy(1, 0.0), _noisy(99, 0.0)
    assert np.array_equal(a.readings(), b.readings())
    assert np.array_equal(a.readings(), a.field.rho.ravel())
    unclipped = _noisy(3, 0.1, clip=False).readings()
    assert (unclipped < 0).any()  # noise around ~0 far from the source goes negative


def test_clipping_of_negative_values():
    for clip in (True, False):
        core = PlantCore(PlantParams(clip_negative=clip, sources=()), NO_ROBOTS)
        rho = np.zeros((29, 29))
        rho[3, 4] = -2.0
        rho[10, 10] = 5.0
        rho[0, 0] = -0.5
        core.field.rho[:] = rho
        r = core.readings()
        assert r.shape == (841,)
        if clip:
            assert r[3 * 29 + 4] == 0.0 and r[0] == 0.0 and r[10 * 29 + 10] == 5.0
            assert core.total_pollution() == 5.0
        else:
            assert r[3 * 29 + 4] == -2.0 and r[0] == -0.5
            assert core.total_pollution() == pytest.approx(2.5)
        assert core.overdose() == pytest.approx(2.5)
        assert r is not core.field.rho  # a copy
        r[:] = 7.0
        assert core.field.rho[10, 10] == 5.0


def test_trajectory_samples_and_initial_chunk():
    core = PlantCore(PlantParams(traj_every=5), np.array([[0.2, 0.3], [0.6, 0.7]]))
    first = core.initial_chunk()
    assert first.t == [0.0] and first.P == [0.0] and first.positions == [((0.2, 0.3), (0.6, 0.7))]
    chunk = core.advance(12)
    assert len(chunk.t) == len(chunk.P) == 12
    assert chunk.traj_t == pytest.approx([0.01, 0.02])
    assert len(chunk.positions) == 2 and len(chunk.positions[0]) == 2
    chunk = core.advance(3, chunk)  # appends
    assert len(chunk.t) == 15 and chunk.traj_t == pytest.approx([0.01, 0.02, 0.03])
    assert core.step == 15 and core.t == pytest.approx(0.03)


def test_steps_of():
    assert steps_of(5.0, 0.002) == 2500
    assert steps_of(0.4, 0.002) == 200
    assert steps_of(0.2, 0.002) == 100
    assert steps_of(0.0, 0.002) == 0


# --- bodies ----------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(
    st.tuples(st.floats(0.3, 0.7), st.floats(0.3, 0.7)),
    st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    st.integers(1, 200),
)
def test_exact_constant_acceleration(p0, a, n):
    dt = 0.002
    b = Bodies(np.array([p0]))
    b.hold(0, a, 1.0)
    for _ in range(n):
        b.step(dt)
    t = n * dt
    p0, a = np.array(p0), np.array(a)
    assert np.allclose(b.p[0], p0 + 0.5 * a * t * t, rtol=0, atol=1e-13)
    assert np.allclose(b.v[0], a * t, rtol=0, atol=1e-13)
    assert b.spray[0] == 1.0


def test_kinematics_with_initial_velocity_and_two_holds():
    b = Bodies(np.array([[0.5, 0.5]]))
    b.hold(0, (1.0, -0.5), 0.0)
    for _ in range(100):
        b.step(0.001)
    p1, v1 = b.p[0].copy(), b.v[0].copy()
    assert np.allclose(v1, (0.1, -0.05), atol=1e-15)
    b.hold(0, (-2.0, 0.0), 0.0)
    for _ in range(50):
        b.step(0.001)
    t = 0.05
    assert np.allclose(b.p[0], p1 + v1 * t + 0.5 * np.array([-2.0, 0.0]) * t * t, atol=1e-14)
    assert np.allclose(b.v[0], v1 + np.array([-2.0, 0.0]) * t, atol=1e-14)


def test_clamping_to_the_unit_square():
    b = Bodies(np.array([[0.99, 0.01], [0.5, 0.5], [0.0, 1.0]]))
    b.v[:] = [[5.0, -5.0], [0.0, 0.0], [-1.0, 1.0]]
    b.hold(1, (100.0, -100.0), 0.0)
    for _ in range(20):
        b.step(0.01)
        assert (b.p >= 0.0).all() and (b.p <= 1.0).all()
    assert np.array_equal(b.p[0], [1.0, 0.0])
    assert np.array_equal(b.p[1], [1.0, 0.0])
    assert np.array_equal(b.p[2], [0.0, 1.0])


def test_halt_and_len():
    b = Bodies(np.array([[0.5, 0.5], [0.2, 0.2]]))
    assert len(b) == 2 and b.v.shape == b.a.shape == (2, 2) and (b.v == 0).all()
    b.hold(0, (1.0, 1.0), 3.0)
    b.step(0.1)
    b.halt(0)
    p = b.p[0].copy()
    assert (b.v[0] == 0).all() and (b.a[0] == 0).all() and b.spray[0] == 0.0
    b.step(0.1)
    assert np.array_equal(b.p[0], p)
    assert np.array_equal(b.p[1], [0.2, 0.2])
    assert len(Bodies(np.zeros((0, 2)))) == 0
