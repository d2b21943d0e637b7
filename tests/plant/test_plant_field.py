"""plant.field: the 5-point Laplacian with ghost nodes, and the time integrators."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from diffmas.plant.field import MATMUL_MAX_M, DiffusionField, laplacian, second_difference
from diffmas.plant.grid import Grid

U3 = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 10.0]])


def test_hand_computed_3x3_dirichlet():
    # h = 0.5 -> 1/h^2 = 4; ghosts are 0.
    expect = 4.0 * np.array([[2.0, 1.0, -4.0], [-3.0, 0.0, -6.0], [-16.0, -10.0, -26.0]])
    assert np.array_equal(laplacian(U3, 0.5, "dirichlet"), expect)


def test_hand_computed_3x3_neumann():
    # ghosts equal their interior neighbour.
    expect = 4.0 * np.array([[4.0, 3.0, 2.0], [1.0, 0.0, 0.0], [-2.0, -2.0, -6.0]])
    assert np.array_equal(laplacian(U3, 0.5, "neumann"), expect)


def test_input_untouched_and_out_used():
    u = U3.copy()
    out = np.empty_like(u)
    r = laplacian(u, 0.5, "neumann", out=out)
    assert r is out
    assert np.array_equal(u, U3)
    assert np.array_equal(out, laplacian(U3, 0.5, "neumann"))


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 12).flatmap(lambda m: arrays(np.float64, (m, m), elements=st.floats(-1e3, 1e3))),
       st.sampled_from([1 / 30, 0.1, 1.0]))
def test_neumann_conserves_mass(u, h):
    lap = laplacian(u, h, "neumann")
    scale = (np.abs(u).sum() + 1.0) / (h * h)
    assert abs(lap.sum()) <= 1e-12 * scale


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 10), st.floats(0.1, 100.0), st.sampled_from([1 / 30, 0.25]))
def test_constant_field(m, c, h):
    u = np.full((m, m), c)
    assert np.allclose(laplacian(u, h, "neumann"), 0.0, atol=1e-9 * c / h**2)
    d = laplacian(u, h, "dirichlet")
    # edges lose c/h^2 per missing neighbour (corners two), interior zero
    missing = np.zeros((m, m))
    missing[0, :] += 1
    missing[-1, :] += 1
    missing[:, 0] += 1
    missing[:, -1] += 1
    assert np.allclose(d, -missing * c / h**2, rtol=1e-12, atol=1e-9 * c / h**2)
    assert (d[missing > 0] < 0).all()


def _nodes(intervals):
    x = np.arange(1, intervals) / intervals
    return np.meshgrid(x, x, indexing="ij")


def test_neumann_ghost_rule_exact_eigenvector():
    """With ghost = interior neighbour, the discrete Neumann eigenfunctions are cosines on
    the shifted interval [h/2, 1 - h/2] (length L = 1 - h): cos(pi (x - h/2)/L) is an exact
    eigenvector with eigenvalue -(8/h^2) sin^2(pi h / (2 L)), which tends to -2 pi^2 / L^2
    at second order."""
    errs = []
    for n in (32, 64, 128):
        h, L = 1.0 / n, 1.0 - 1.0 / n
        X, Y = _nodes(n)
        u = np.cos(np.pi * (X - h / 2) / L) * np.cos(np.pi * (Y - h / 2) / L)
        lam_d = -(8.0 / h**2) * np.sin(np.pi * h / (2 * L)) ** 2
        lap = laplacian(u, h, "neumann")
        assert np.allclose(lap, lam_d * u, rtol=0, atol=1e-9 * abs(lam_d))
        lam_c = -2 * np.pi**2 / L**2
        errs.append(np.abs(lap - lam_c * u).max())
    for a, b in zip(errs, errs[1:]):
        assert 3.6 < a / b < 4.4


def test_neumann_second_order_on_cos_cos_eigenfunction():
    """cos(pi x) cos(pi y): eigenvalue -2 pi^2 of the continuous Neumann problem.  Away from
    the edge rows (where the ghost sits at x = h/2 rather than x = 0, an O(1) local error of
    this ghost convention) the 5-point stencil is second order."""
    errs = []
    for n in (16, 32, 64):
        h = 1.0 / n
        X, Y = _nodes(n)
        u = np.cos(np.pi * X) * np.cos(np.pi * Y)
        lap = laplacian(u, h, "neumann")
        res = (lap - (-2 * np.pi**2) * u)[1:-1, 1:-1]
        errs.append(np.abs(res).max() / np.abs(u[1:-1, 1:-1]).max())
        # The edge rows are governed by the ghost rule: ghost = u(h) instead of u(-h).
        edge = lap[0, 1:-1] - (-2 * np.pi**2) * u[0, 1:-1]
        expect_edge = (u[0, 1:-1] - np.cos(np.pi * 0.0) * np.cos(np.pi * Y[0, 1:-1])) / h**2
        assert np.allclose(edge, expect_edge, atol=5 * errs[-1] + 1e-9)
        assert np.abs(expect_edge).max() > 0.5  # O(1): this convention is not 2nd order at x = 0
    for a, b in zip(errs, errs[1:]):
        assert 3.6 < a / b < 4.4
    assert errs[-1] < 0.01


def test_dirichlet_second_order_on_sin_sin_eigenfunction():
    errs = []
    for n in (16, 32, 64):
        h = 1.0 / n
        X, Y = _nodes(n)
        u = np.sin(np.pi * X) * np.sin(np.pi * Y)  # zero on the boundary: ghost = 0 is exact
        lap = laplacian(u, h, "dirichlet")
        lam_d = -(8.0 / h**2) * np.sin(np.pi * h / 2) ** 2
        assert np.allclose(lap, lam_d * u, rtol=0, atol=1e-9 * abs(lam_d))
        errs.append(np.abs(lap + 2 * np.pi**2 * u).max())
    for a, b in zip(errs, errs[1:]):
        assert 3.6 < a / b < 4.4


@settings(max_examples=60, deadline=None)
@given(st.integers(1, MATMUL_MAX_M).flatmap(lambda m: arrays(np.float64, (m, m), elements=st.floats(-1e3, 1e3))),
       st.sampled_from(["neumann", "dirichlet"]), st.sampled_from([1 / 30, 0.1]))
def test_the_matrix_product_laplacian_is_the_stencil(u, boundary, h):
    """(D u + u D) / h²: the same operator as the 5-point stencil with its ghost rule."""
    d = second_difference(len(u), boundary)
    assert np.array_equal(d, d.T)
    scale = (np.abs(u).max() + 1.0) / (h * h)
    assert np.allclose((d @ u + u @ d) / (h * h), laplacian(u, h, boundary), rtol=0, atol=1e-13 * scale)


@pytest.mark.parametrize("intervals", [2, 30, MATMUL_MAX_M + 1, MATMUL_MAX_M + 2])
@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_the_field_rate_is_k_laplacian_plus_forcing_on_either_path(intervals, boundary):
    g = Grid(intervals)
    f = DiffusionField(g, 0.05, boundary, "rk4")
    assert (f._op is not None) == (g.m <= MATMUL_MAX_M)
    u = np.random.default_rng(intervals).random((g.m, g.m))
    src = np.arange(g.size, dtype=float)
    r = f.rate(u, 0.3, lambda t: src * t)
    expect = 0.05 * laplacian(u, g.h, boundary) + 0.3 * src.reshape(u.shape)
    assert np.allclose(r, expect, rtol=1e-12, atol=1e-12 * np.abs(expect).max())
    if boundary == "neumann":  # zero flux: the operator alone keeps the mass
        assert abs(f.rate(u, 0.0, lambda t: np.zeros(g.size)).sum()) <= 1e-12 * np.abs(u).sum() / g.h**2


# --- time integration -----------------------------------------------------------
def _mode_field(intervals, k, integrator):
    g = Grid(intervals)
    f = DiffusionField(g, k, "neumann", integrator)
    h, L = g.h, 1.0 - g.h
    X, Y = _nodes(intervals)
    u0 = np.cos(np.pi * (X - h / 2) / L) * np.cos(2 * np.pi * (Y - h / 2) / L)
    lam = -(4.0 / h**2) * (np.sin(np.pi * h / (2 * L)) ** 2 + np.sin(np.pi * h / L) ** 2)
    f.rho[:] = u0
    return f, u0, k * lam


def _run(f, dt, steps, forcing):
    for n in range(steps):
        f.step(n * dt, dt, forcing)


def test_integrators_against_the_exact_semi_discrete_solution():
    """An exact eigenvector of the discrete operator decays as exp(k lam t): RK4 is 4th order,
    Euler 1st order in dt."""
    zero = lambda t: np.zeros(81)  # noqa: E731
    T = 0.5
    errs = {}
    for integ in ("euler", "rk4"):
        for dt in (0.002, 0.001):
            f, u0, lam = _mode_field(10, 0.05, integ)
            _run(f, dt, int(round(T / dt)), zero)
            exact = np.exp(lam * T) * u0
            errs[integ, dt] = np.abs(f.rho - exact).max() / np.abs(exact).max()
    assert 1.8 < errs["euler", 0.002] / errs["euler", 0.001] < 2.2
    assert errs["euler", 0.002] > 1e-3
    assert errs["rk4", 0.002] < 1e-7
    assert errs["rk4", 0.002] / max(errs["rk4", 0.001], 1e-300) > 10


def test_time_dependent_forcing_is_evaluated_at_the_right_times():
    g = Grid(4)
    dt, steps = 0.01, 100

    def f(t):
        out = np.zeros(g.size)
        out[4] = t * t  # the centre node
        return out

    for integ in ("euler", "rk4"):
        d = DiffusionField(g, 0.0, "neumann", integ)
        _run(d, dt, steps, f)
        T = dt * steps
        got = d.rho.ravel()[4]
        if integ == "rk4":
            assert got == pytest.approx(T**3 / 3, rel=1e-12)  # Simpson: exact for t^2
        else:
            left = sum(dt * (n * dt) ** 2 for n in range(steps))  # left Riemann sum
            assert got == pytest.approx(left, rel=1e-12)
        assert np.count_nonzero(d.rho) == 1


def test_euler_and_rk4_close_at_model_parameters():
    g = Grid(30)
    dt = 0.002
    k = g.nearest(0.75, 0.35)

    def src(t):
        out = np.zeros(g.size)
        out[k] = 20.0 * np.exp(-t)
        return out

    fields = {}
    for integ in ("euler", "rk4"):
        d = DiffusionField(g, 0.01, "neumann", integ)
        _run(d, dt, 250, src)
        fields[integ] = d.rho.copy()
    scale = np.abs(fields["rk4"]).max()
    diff = np.abs(fields["euler"] - fields["rk4"]).max() / scale
    assert 0 < diff < 2e-3
    # Euler integrates the source as a left Riemann sum: mass is high by ~dt/2 relative (0.1 %).
    assert abs(fields["euler"].sum() - fields["rk4"].sum()) / fields["rk4"].sum() < 1.2e-3
