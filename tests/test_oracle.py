"""Checks of the independent reference implementation harness/oracle.py."""

import math

import numpy as np
import pytest

from harness import oracle
from tests.tolerance import assert_close

DT = 0.002


def source_integral(rate, decay, steps, dt, integrator):
    """What an exact-mass-conserving scheme must accumulate from one nodal source."""
    f = lambda t: rate * math.exp(-decay * t)  # noqa: E731
    total = 0.0
    for n in range(steps):
        t = n * dt
        if integrator == "rk4":
            total += dt / 6.0 * (f(t) + 4.0 * f(t + dt / 2) + f(t + dt))
        else:
            total += dt * f(t)
    return total


# --------------------------------------------------------------------- conventions

def test_nearest_node_half_up():
    assert oracle.nearest_node(0.75, 0.35, 30) == (23, 11)  # 22.5 -> 23, 10.5 -> 11
    assert oracle.nearest_node(0.25, 0.5, 30) == (8, 15)
    assert oracle.nearest_node(0.74, 0.5, 30) == (22, 15)
    assert oracle.nearest_node(0.0, 0.5, 30) is None
    assert oracle.nearest_node(0.01, 0.5, 30) is None
    assert oracle.nearest_node(0.99, 0.5, 30) is None
    assert oracle.nearest_node(1.0, 1.0, 30) is None
    assert oracle.nearest_node(0.02, 0.98, 30) == (1, 29)


def test_source_lands_on_node_23_11():
    res = oracle.simulate(dict(duration=DT, clip_negative=False))
    rho = np.array(res["rho_final"])
    assert rho.shape == (29, 29)
    a, b = np.unravel_index(np.argmax(rho), rho.shape)
    assert (a + 1, b + 1) == (23, 11)
    # after one RK4 step the neighbours got something via diffusion, the rest nothing
    injected = source_integral(20, 1, 1, DT, "rk4")
    assert rho.sum() == pytest.approx(injected, rel=1e-12)
    assert 0.9 * injected < rho[22, 10] < injected  # a few % already diffused away
    assert rho[21, 10] > 0 and rho[22, 9] > 0
    assert rho[20, 10] > 0  # RK4 reaches two nodes away within one step
    assert rho[22 - 5, 10] == 0.0


@pytest.mark.parametrize("pos", [[0.01, 0.5], [0.5, 0.99], [1.0, 0.3], [0.0, 0.0]])
def test_source_on_boundary_node_has_no_effect(pos):
    res = oracle.simulate(dict(duration=0.1, sources=[{"position": pos, "rate": 20, "decay": 1}]))
    assert max(res["P"]) == 0.0


def test_laplacian_stencils():
    h = 1 / 30
    ones = np.ones((29, 29))
    assert np.allclose(oracle.laplacian(ones, h, "neumann"), 0.0, atol=1e-9)
    lap = oracle.laplacian(ones, h, "dirichlet") * h * h
    assert lap[0, 0] == pytest.approx(-2.0) and lap[0, 5] == pytest.approx(-1.0)
    assert lap[5, 5] == pytest.approx(0.0)
    x = np.arange(1, 30) * h
    X, Y = np.meshgrid(x, x, indexing="ij")
    lapq = oracle.laplacian(X ** 2 + 3 * Y ** 2, h, "dirichlet")
    assert np.allclose(lapq[1:-1, 1:-1], 8.0, rtol=1e-9)


def test_layout_and_ids():
    assert oracle.grid_layout(1) == [[0.5, 0.5]]
    lay = oracle.grid_layout(3)
    assert lay[1] == [0.25, 0.5]  # id = a*n + b, a the x index
    assert lay[3] == [0.5, 0.25]
    assert len(oracle.grid_layout(9)) == 81


def test_voronoi_ties_to_lower_id_and_fast_matches_plain():
    h = 1 / 30
    sensors = np.array([[i * h, j * h] for i in range(1, 30) for j in range(1, 30)])
    # 2x2 layout: the column x = 0.5 is an exact tie, must go to the lower id (a = 0)
    pos = oracle.grid_layout(2)
    owner = oracle.voronoi_owner_fast(sensors, pos, 1e-12)
    col = np.isclose(sensors[:, 0], 0.5)
    assert set(owner[col & (sensors[:, 1] < 0.5)]) == {0}
    assert set(owner[col & (sensors[:, 1] > 0.5)]) == {1}
    centre = np.isclose(sensors[:, 0], 0.5) & np.isclose(sensors[:, 1], 0.5)
    assert owner[centre][0] == 0
    assert np.array_equal(owner, oracle.voronoi_owner(sensors, pos, 1e-12))
    # coincident robots: the higher id gets nothing
    owner = oracle.voronoi_owner_fast(sensors, [[0.3, 0.3], [0.3, 0.3]], 1e-12)
    assert set(owner) == {0}
    rng = np.random.default_rng(1)
    for _ in range(5):
        pos = rng.random((7, 2)).tolist()
        assert np.array_equal(oracle.voronoi_owner_fast(sensors, pos, 1e-12),
                              oracle.voronoi_owner(sensors, pos, 1e-12))


# --------------------------------------------------------------------- plant

@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_neumann_conserves_mass_exactly(integrator):
    steps = 400
    res = oracle.simulate(dict(duration=steps * DT, integrator=integrator, clip_negative=False))
    assert len(res["P"]) == steps + 1 and res["P"][0] == 0.0
    for n in (1, 7, 100, steps):
        want = source_integral(20.0, 1.0, n, DT, integrator)
        assert res["P"][n] == pytest.approx(want, rel=1e-11)
    assert res["t"][steps] == pytest.approx(steps * DT)


def test_two_sources_add_and_decay_setting():
    srcs = [{"position": [0.2, 0.2], "rate": 5.0, "decay": 0.5},
            {"position": [0.8, 0.6], "rate": 7.0, "decay": 2.0}]
    res = oracle.simulate(dict(duration=0.2, sources=srcs, clip_negative=False))
    want = source_integral(5, 0.5, 100, DT, "rk4") + source_integral(7, 2.0, 100, DT, "rk4")
    assert res["P_final"] == pytest.approx(want, rel=1e-11)


def test_dirichlet_loses_mass():
    res = oracle.simulate(dict(duration=2.0, boundary="dirichlet", clip_negative=False))
    neu = oracle.simulate(dict(duration=2.0, clip_negative=False))
    injected = source_integral(20, 1, 1000, DT, "rk4")
    assert neu["P_final"] == pytest.approx(injected, rel=1e-11)
    assert res["P_final"] < 0.95 * injected
    # cumulative loss through the boundary (injected - P) never decreases
    inj = np.array([source_integral(20, 1, n, DT, "rk4") for n in range(0, 1001, 50)])
    loss = inj - np.array(res["P"][::50])
    assert np.all(np.diff(loss) > 0)
    assert min(np.array(res["rho_final"]).ravel()) >= 0.0


def test_mass_balance_with_robots_counts_every_spray():
    # two static robots whose nearest node is the same (15,15): both sprays must count
    cfg = dict(duration=1.0, positions=[[0.5, 0.5], [0.51, 0.5]], mobile=False,
               spray_gain=50.0, clip_negative=False, sources=[{"position": [0.5, 0.5], "rate": 20, "decay": 1}])
    res = oracle.simulate(cfg)
    injected = source_integral(20, 1, 500, DT, "rk4")
    assert res["total_sprayed"] > 0.1
    assert res["P_final"] == pytest.approx(injected - res["total_sprayed"], rel=1e-10)
    one = oracle.simulate(dict(cfg, positions=[[0.5, 0.5]], spray_gain=25.0))
    # two robots at gain 50 over two half cells spray more than one at gain 25
    assert res["total_sprayed"] > 1.5 * one["total_sprayed"]


# --------------------------------------------------------------------- robots

def test_nothing_happens_before_start_time():
    free = oracle.simulate(dict(duration=0.6))
    ctl = oracle.simulate(dict(duration=0.6, grid=2, spray_gain=81))
    n0 = 200
    assert ctl["P"][: n0 + 1] == free["P"][: n0 + 1]
    assert ctl["P"][n0 + 1] < free["P"][n0 + 1]
    for r in range(4):
        tr = np.array(ctl["trajectories"][str(r)])
        assert tr.shape == (301, 3)
        assert np.all(tr[: n0 + 1, 1:] == tr[0, 1:])
        assert np.any(tr[n0 + 1, 1:] != tr[0, 1:])


def test_first_command_zero_order_hold_and_spray():
    """One mobile robot: its first command is kp*(c - p) from rho(0.4), held for 0.2 s."""
    free = oracle.simulate(dict(duration=0.4))
    rho = np.maximum(np.array(free["rho_final"]), 0.0).ravel()
    h = 1 / 30
    sensors = np.array([[i * h, j * h] for i in range(1, 30) for j in range(1, 30)])
    c = (rho[:, None] * sensors).sum(0) / rho.sum()
    p0 = np.array([0.5, 0.5])
    a = 3.0 * (c - p0)
    res = oracle.simulate(dict(duration=0.61, grid=1, spray_gain=320))
    tr = np.array(res["trajectories"]["0"])
    T = 0.2
    assert tr[300, 0] == pytest.approx(0.6)
    assert tr[300, 1:] == pytest.approx(p0 + 0.5 * a * T * T, abs=1e-12)
    assert tr[201, 1:] == pytest.approx(p0 + 0.5 * a * DT * DT, abs=1e-14)
    # spray of the first 0.2 s: gain * mean over the whole field (one robot owns every sensor)
    s = 320 * rho.mean()
    mid = oracle.simulate(dict(duration=0.4 + 50 * DT, grid=1, spray_gain=320, clip_negative=False))
    injected = source_integral(20, 1, 250, DT, "rk4")
    assert mid["total_sprayed"] == pytest.approx(s * 50 * DT, rel=1e-12)
    assert mid["P_final"] == pytest.approx(injected - s * 50 * DT, rel=1e-10)


def test_coincident_robot_gets_empty_cell_and_stays():
    # duration 0.6: a single control update (t = 0.4), held to the end
    res = oracle.simulate(dict(duration=0.6, positions=[[0.5, 0.5], [0.5, 0.5]], spray_gain=100))
    alone = oracle.simulate(dict(duration=0.6, positions=[[0.5, 0.5]], spray_gain=100))
    assert res["positions_final"][1] == [0.5, 0.5]  # empty cell: target = own position
    assert res["positions_final"][0] == alone["positions_final"][0]
    assert res["positions_final"][0] != [0.5, 0.5]
    # robot 1 sprays nothing (empty cell), robot 0 sprays exactly as if alone
    assert res["total_sprayed"] == alone["total_sprayed"] > 0
    assert res["P"] == alone["P"]


def test_static_robots_never_move():
    res = oracle.simulate(dict(duration=1.0, grid=3, mobile=False, spray_gain=36))
    for r, p in enumerate(oracle.grid_layout(3)):
        tr = np.array(res["trajectories"][str(r)])
        assert np.all(tr[:, 1] == p[0]) and np.all(tr[:, 2] == p[1])
    assert res["total_sprayed"] > 0


def test_positions_clamped_to_domain():
    res = oracle.simulate(dict(duration=1.5, positions=[[0.9, 0.9]], kp=300.0, kv=0.0,
                               spray_gain=1.0, sources=[{"position": [0.97, 0.97], "rate": 20, "decay": 0}]))
    tr = np.array(res["trajectories"]["0"])
    assert tr[:, 1:].min() >= 0.0 and tr[:, 1:].max() <= 1.0
    assert tr[:, 1:].max() == 1.0


def test_diagonal_symmetry_centred_source_2x2():
    """Centred source, 2x2: the x<->y mirror is a symmetry even with ties to the lower id."""
    res = oracle.simulate(dict(duration=2.0, grid=2, spray_gain=81,
                               sources=[{"position": [0.5, 0.5], "rate": 20, "decay": 1}]))
    T = {r: np.array(res["trajectories"][str(r)]) for r in range(4)}
    assert np.allclose(T[0][:, 1], T[0][:, 2], atol=1e-9)
    assert np.allclose(T[3][:, 1], T[3][:, 2], atol=1e-9)
    assert np.allclose(T[1][:, 1], T[2][:, 2], atol=1e-9)
    assert np.allclose(T[1][:, 2], T[2][:, 1], atol=1e-9)
    # all move towards the centre
    for r in range(4):
        p0, p1 = T[r][0, 1:], T[r][-1, 1:]
        assert np.linalg.norm(p1 - 0.5) < np.linalg.norm(p0 - 0.5) - 0.02


def test_fourfold_symmetry_without_ties():
    """intervals=31 (no node on x=0.5) and four mirror-image sources: the 2x2 group keeps
    the full square symmetry."""
    q = [10 / 31, 21 / 31]
    srcs = [{"position": [x, y], "rate": 5, "decay": 1} for x in q for y in q]
    res = oracle.simulate(dict(duration=2.0, intervals=31, grid=2, spray_gain=81, sources=srcs))
    T = {r: np.array(res["trajectories"][str(r)])[:, 1:] for r in range(4)}
    assert np.allclose(T[3], 1.0 - T[0], atol=1e-9)
    assert np.allclose(T[1][:, 0], T[0][:, 0], atol=1e-9)
    assert np.allclose(T[1][:, 1], 1.0 - T[0][:, 1], atol=1e-9)
    assert np.allclose(T[2][:, 0], 1.0 - T[0][:, 0], atol=1e-9)
    assert np.allclose(T[0][:, 0], T[0][:, 1], atol=1e-9)
    assert np.linalg.norm(T[0][-1] - T[0][0]) > 1e-3


# --------------------------------------------------------------------- metrics / study

@pytest.fixture(scope="module")
def runs_4x4():
    return {
        "rk4": oracle.simulate(dict(grid=4, spray_gain=20.25)),
        "euler": oracle.simulate(dict(grid=4, spray_gain=20.25, integrator="euler")),
        "static": oracle.simulate(dict(grid=4, spray_gain=20.25, mobile=False)),
    }


def test_metrics_definitions(runs_4x4):
    res = runs_4x4["rk4"]
    P, t = np.array(res["P"]), np.array(res["t"])
    assert len(P) == 2501 and len(res["trajectories"]["5"]) == 2501
    assert res["P_max"] == P.max() and res["t_max"] == t[np.argmax(P)]
    assert res["P_final"] == P[-1]
    assert res["P_integ"] == pytest.approx(np.sum(0.5 * (P[1:] + P[:-1]) * DT), rel=1e-12)
    assert res["P_integ"] == pytest.approx(np.trapezoid(P, t) if hasattr(np, "trapezoid") else np.trapz(P, t), rel=1e-12)


def test_euler_matches_rk4_within_0p1_percent(runs_4x4):
    a, b = runs_4x4["rk4"], runs_4x4["euler"]
    for key in ("P_max", "P_final", "P_integ"):
        assert abs(a[key] - b[key]) <= 1e-3 * abs(a[key]), key
    assert abs(a["t_max"] - b["t_max"]) <= 1e-3 * a["t_max"] + 1e-9


def test_mobile_beats_static(runs_4x4):
    mob, sta = runs_4x4["rk4"], runs_4x4["static"]
    for key in ("P_max", "P_final", "P_integ"):
        assert mob[key] < sta[key]
    two_m = oracle.simulate(dict(grid=2, spray_gain=81, integrator="euler"))
    two_s = oracle.simulate(dict(grid=2, spray_gain=81, integrator="euler", mobile=False))
    assert two_m["P_final"] < two_s["P_final"]
    # robust shape of Table III: 4x4 mobile ends well below a quarter of 1x1 static
    base = oracle.simulate(dict(grid=1, spray_gain=320, mobile=False, integrator="euler"))
    assert mob["P_final"] < 0.3 * base["P_final"]
    assert sta["P_final"] < 0.6 * base["P_final"]


def test_oracle_regression_pin(runs_4x4):
    """Pins the oracle's own 4x4 mobile numbers (guards accidental edits of the oracle).

    The numbers were typed from another machine's run: CROSS_MACHINE_RTOL (tests/tolerance.py)."""
    res = runs_4x4["rk4"]
    pin = {"P_max": 10.701333100057132, "t_max": 1.298, "P_final": 1.9522977893027567, "P_integ": 30.850399963162086,
           "robot 0 final position": [0.31507973237355846, 0.1050253552581122]}
    got = {**{k: res[k] for k in ("P_max", "t_max", "P_final", "P_integ")}, "robot 0 final position": res["positions_final"][0]}
    assert_close(got, pin, "the oracle's 4x4 mobile run")
