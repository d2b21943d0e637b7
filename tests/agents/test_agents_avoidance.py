"""The avoidance core: Ge & Cui force = −gradient of its potential, the fractional danger
map, forbidden zones and moved targets, and the command law with avoidance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from diffmas.agents.avoidance import (
    AvoidParams,
    Sensed,
    avoid,
    command,
    danger,
    fractional_potential,
    fractional_slope,
    ge_cui_force,
    ge_cui_potential,
    safe_target,
    swept,
    threshold_distance,
)
from diffmas.agents.control import ControlParams
from diffmas.plant.grid import Grid
from tests.agents.builtin import control_tick

P = AvoidParams(body_radius=0.015, a_max=4.0, rho0=0.15, eta=0.002)
R_MIN, R_MAX = 1.0 / 30.0, 20.0 / 30.0


def _fd_force(p: np.ndarray, v: np.ndarray, o: Sensed, h: float = 1e-7) -> np.ndarray:
    """−∇_p U − ∇_v U by central differences."""
    g = np.zeros(2)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        g[k] += (ge_cui_potential(p + e, v, o, P) - ge_cui_potential(p - e, v, o, P)) / (2 * h)
        g[k] += (ge_cui_potential(p, v + e, o, P) - ge_cui_potential(p, v - e, o, P)) / (2 * h)
    return -g


OBSTACLES = {
    "point": Sensed("circle", np.array([0.5, 0.5]), radius=0.0, velocity=np.array([0.1, -0.2]), moving=True),
    "circle": Sensed("circle", np.array([0.5, 0.5]), radius=0.05, velocity=np.array([-0.3, 0.0]), moving=True),
    "polygon": Sensed("polygon", np.array([0.5, 0.5]), vertices=np.array([[0.45, 0.47], [0.58, 0.45], [0.55, 0.56],
                                                                          [0.47, 0.53]]),
                      velocity=np.array([0.0, 0.25]), moving=True),
}


@settings(max_examples=120, deadline=None)
@given(st.sampled_from(sorted(OBSTACLES)), st.floats(0.0, 2 * math.pi), st.floats(0.03, 0.2),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_ge_cui_force_is_minus_the_gradient_in_position_and_velocity(name, theta, reach, vx, vy):
    o = OBSTACLES[name]
    p = o.center + (reach + 0.05) * np.array([math.cos(theta), math.sin(theta)])
    v = np.array([vx, vy])
    u = ge_cui_potential(p, v, o, P)
    assume(0.0 < u < math.inf)
    # stay clear of the potential's kinks (edge of the influence, vertex switch-over)
    for dp in (np.array([1e-5, 0]), np.array([0, 1e-5])):
        assume(0.0 < ge_cui_potential(p + dp, v, o, P) < math.inf and 0.0 < ge_cui_potential(p - dp, v, o, P) < math.inf)
        assume(0.0 < ge_cui_potential(p, v + dp, o, P) < math.inf and 0.0 < ge_cui_potential(p, v - dp, o, P) < math.inf)
    f, hit = ge_cui_force(p, v, o, P)
    assert not hit
    fd = _fd_force(p, v, o)
    assert np.allclose(f, fd, rtol=2e-4, atol=1e-6 * max(1.0, float(np.hypot(*fd))))


def test_ge_cui_model_formula_for_a_point_obstacle():
    """Ge & Cui's formula verbatim (ρ_s in the F_rep2 denominator) for a point obstacle and no body."""
    params = AvoidParams(body_radius=0.0, a_max=2.0, rho0=0.3, eta=0.01)
    o = Sensed("circle", np.array([0.0, 0.0]), velocity=np.array([0.05, 0.0]), moving=True)
    p, v = np.array([0.2, 0.1]), np.array([-0.6, 0.1])
    n = (o.center - p) / np.hypot(*(o.center - p))
    rel = v - o.velocity
    v_ro = rel @ n
    rho_s = np.hypot(*p)
    rho_m = v_ro ** 2 / (2 * params.a_max)
    d = rho_s - rho_m
    perp = rel - v_ro * n
    want = -params.eta / d ** 2 * (1 + v_ro / params.a_max) * n + params.eta * v_ro * perp / (rho_s * params.a_max * d ** 2)
    f, hit = ge_cui_force(p, v, o, params)
    assert not hit and np.allclose(f, want)


def test_ge_cui_zero_when_receding_or_out_of_range():
    o = OBSTACLES["circle"]
    p = o.center + np.array([0.1, 0.0])
    assert np.all(ge_cui_force(p, np.array([1.0, 0.0]) + o.velocity, o, P)[0] == 0.0)  # moving away
    far = o.center + np.array([0.5, 0.0])
    assert np.all(ge_cui_force(far, np.array([-0.1, 0.0]) + o.velocity, o, P)[0] == 0.0)


def test_unavoidable_collision_brakes_at_a_max_and_is_counted():
    o = Sensed("circle", np.array([0.5, 0.5]), radius=0.05, moving=True)
    p = np.array([0.6, 0.5])           # gap 0.05 − 0.015 = 0.035
    v = np.array([-1.0, 0.0])           # ρ_m = 1 / 8 = 0.125 > gap
    f, hit = ge_cui_force(p, v, o, P)
    assert hit and np.allclose(f, [P.a_max, 0.0])
    rep = avoid(p, v, [o], np.zeros((0, 2)), P)
    assert rep.unavoidable == 1 and np.allclose(rep.brake, [1.0, 0.0])
    a = command(np.array([-3.0, 0.0]), rep, P)  # the CVT pull towards the obstacle is overridden
    assert np.allclose(a, [P.a_max, 0.0])


@pytest.mark.parametrize("n", [0.5, 1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0])
def test_fractional_potential_ends_and_monotone(n):
    assert fractional_potential(np.array([R_MIN]), n, R_MIN, R_MAX)[0] == pytest.approx(1.0)
    assert fractional_potential(np.array([R_MAX]), n, R_MIN, R_MAX)[0] == pytest.approx(0.0, abs=1e-12)
    assert fractional_potential(np.array([0.0, R_MIN / 2]), n, R_MIN, R_MAX) == pytest.approx([1.0, 1.0])
    assert fractional_potential(np.array([2 * R_MAX]), n, R_MIN, R_MAX)[0] == 0.0
    r = np.linspace(R_MIN, R_MAX, 500)
    u = fractional_potential(r, n, R_MIN, R_MAX)
    assert np.all(np.diff(u) < 0)
    thr = threshold_distance(n, 0.8, R_MIN, R_MAX)
    assert fractional_potential(np.array([thr]), n, R_MIN, R_MAX)[0] == pytest.approx(0.8)
    mid = np.linspace(R_MIN * 1.01, R_MAX * 0.99, 50)
    fd = (fractional_potential(mid + 1e-7, n, R_MIN, R_MAX) - fractional_potential(mid - 1e-7, n, R_MIN, R_MAX)) / 2e-7
    assert np.allclose(fractional_slope(mid, n, R_MIN, R_MAX), fd, rtol=1e-5)


def test_fractional_potential_is_continuous_as_n_goes_to_2():
    r = np.linspace(R_MIN, R_MAX, 200)
    log_case = fractional_potential(r, 2.0, R_MIN, R_MAX)
    for eps in (1e-3, 1e-4, -1e-4, -1e-3):
        assert np.allclose(fractional_potential(r, 2.0 + eps, R_MIN, R_MAX), log_case, atol=5 * abs(eps))


def test_danger_combines_by_max_and_the_gradient_points_inwards():
    sq = Sensed("polygon", np.array([0.3, 0.3]), vertices=np.array([[0.28, 0.28], [0.32, 0.28], [0.32, 0.32], [0.28, 0.32]]),
                risk=1.2)
    ci = Sensed("circle", np.array([0.7, 0.7]), radius=0.02, risk=2.5)
    pts = Grid(30).nodes
    u, grad = danger(pts, [sq, ci], R_MIN, R_MAX)
    u_sq, _ = danger(pts, [sq], R_MIN, R_MAX)
    u_ci, _ = danger(pts, [ci], R_MIN, R_MAX)
    assert np.array_equal(u, np.maximum(u_sq, u_ci))
    # ∇U by differences
    h = 1e-6
    for k in (100, 400, 700):
        fd = [(danger(pts[k:k + 1] + e, [sq, ci], R_MIN, R_MAX)[0][0] - danger(pts[k:k + 1] - e, [sq, ci], R_MIN, R_MAX)[0][0])
              / (2 * h) for e in (np.array([h, 0]), np.array([0, h]))]
        assert np.allclose(grad[k], fd, rtol=1e-4, atol=1e-8)
    # a moving obstacle is not on the static danger map
    assert np.all(danger(pts, [Sensed("circle", np.array([0.5, 0.5]), 0.05, moving=True)], R_MIN, R_MAX)[0] == 0)


def test_targets_are_moved_out_of_forbidden_zones():
    params = AvoidParams(r_min=R_MIN, r_max=R_MAX, threshold=0.8, margin=0.01)
    ci = Sensed("circle", np.array([0.5, 0.5]), radius=0.02, risk=2.5)
    sq = Sensed("polygon", np.array([0.6, 0.5]), vertices=np.array([[0.58, 0.48], [0.62, 0.48], [0.62, 0.52], [0.58, 0.52]]),
                risk=1.2)
    rng = np.random.default_rng(1)
    for target in rng.uniform(0.3, 0.7, (200, 2)):
        x = safe_target(target, [ci, sq], params, fallback=np.array([0.1, 0.1]))
        u, _ = danger(x, [ci, sq], params.r_min, params.r_max)
        assert u[0] < params.threshold
        if danger(target, [ci, sq], params.r_min, params.r_max)[0][0] < params.threshold:
            assert np.array_equal(x, target)  # a safe target stays where it is


def test_a_target_on_a_vessels_path_goes_sideways():
    vessel = Sensed("polygon", np.array([0.2, 0.4]), vertices=np.array([[0.12, 0.37], [0.28, 0.37], [0.28, 0.43],
                                                                        [0.12, 0.43]]),
                    velocity=np.array([0.5, 0.0]), moving=True)
    x = safe_target(np.array([0.5, 0.41]), [vessel], P, fallback=np.zeros(2))
    assert x[0] == pytest.approx(0.5) and x[1] >= 0.43 + P.body_radius
    assert swept(vessel, 1.0).nearest(x).distance[0] > 0


def _mesh() -> tuple[np.ndarray, np.ndarray]:
    grid = Grid(30)
    xy = grid.nodes
    readings = np.exp(-((xy[:, 0] - 0.75) ** 2 + (xy[:, 1] - 0.35) ** 2) / 0.01)
    return xy, readings


def test_the_builtin_law_without_avoidance_is_the_paper_law_and_with_it_adds_the_repulsion():
    xy, readings = _mesh()
    p, v = np.array([0.5, 0.4]), np.array([0.2, 0.0])
    plain = control_tick(ControlParams(spray_gain=20.0), xy, readings, 0, p, v, np.zeros(0, dtype=int),
                         np.zeros((0, 2)))
    off = control_tick(ControlParams(spray_gain=20.0, avoid=AvoidParams(enabled=False)), xy, readings, 0, p, v,
                       np.zeros(0, dtype=int), np.zeros((0, 2)), obstacles=[OBSTACLES["circle"]])
    assert off.accel == plain.accel and off.action.target == plain.action.target
    vessel = Sensed("circle", np.array([0.6, 0.4]), radius=0.03, velocity=np.array([-0.4, 0.0]), moving=True)
    on = control_tick(ControlParams(spray_gain=20.0, avoid=P), xy, readings, 0, p, v, np.zeros(0, dtype=int),
                      np.zeros((0, 2)), obstacles=[vessel])
    assert on.accel[0] < plain.accel[0]  # pushed back, away from the oncoming vessel
    assert np.hypot(*on.accel) <= P.a_max + 1e-12
    assert on.spray == plain.spray  # avoidance changes the motion, not the spray law
