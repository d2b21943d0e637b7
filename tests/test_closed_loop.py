"""The closed loop over the in-memory bus against the independent oracle (harness/oracle.py)."""

from __future__ import annotations

import pytest

from diffmas.report.metrics import pollution_metrics
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import PAPER, assert_equals_oracle, oracle_config, result_metrics
from tests.runcache import inprocess, oracle_run

KEYS = ("P_max", "P_final", "P_integ")


def _compare(path, overrides=()):
    """Every metric, P(t) and every trajectory sample equal the oracle's (conftest.ORACLE_REL)."""
    s = load_scenario(path, overrides)
    ours = inprocess(s)
    ref = oracle_run(oracle_config(s))
    assert_equals_oracle(result_metrics(ours), ref, s.plant.dt)
    return ours, ref


@pytest.mark.parametrize("name", ["grouping-1x1-static", "grouping-2x2-mobile", "grouping-4x4-mobile",
                                  "grouping-4x4-static"])
def test_paper_scenarios_match_oracle(name):
    _compare(PAPER / f"{name}.toml")


@pytest.mark.parametrize("overrides", [
    ("plant.sources=[{position=[0.3,0.6], rate=15.0, decay=0.5}]",),
    ("plant.diffusivity=0.02",),
    ("duration=2.0",),
    ("plant.boundary=\"dirichlet\"", "plant.integrator=\"euler\""),
    ("agents.grid=3", "agents.spray_gain=36.0"),
])
def test_set_overrides_match_oracle(overrides):
    _compare(PAPER / "grouping-4x4-mobile.toml", overrides)


def test_inprocess_is_deterministic():
    # Two fresh runs, not shared ones.  1 s is enough: the agents move from 0.4 s on, with a
    # control tick every 0.2 s, and a nondeterminism shows in the first tick it touches.
    s = load_scenario(PAPER / "grouping-2x2-mobile.toml", ["duration=1.0"])
    a, b = run_inprocess(assemble(s)), run_inprocess(assemble(s))
    assert a.P == b.P and a.positions == b.positions


def test_polygon_cells_agree_with_discrete_cells():
    """The exact polygon cell with a bilinear density steers like the discrete cell."""
    path = PAPER / "grouping-4x4-mobile.toml"
    disc = pollution_metrics(*_series(load_scenario(path)))
    poly = pollution_metrics(*_series(load_scenario(path, ['agents.cell="polygon"'])))
    for k in KEYS:
        assert poly[k] == pytest.approx(disc[k], rel=0.05), k
    assert poly["P_final"] != disc["P_final"]  # it is a different model, not the same code path


def _series(s):
    r = inprocess(s)
    return r.t, r.P
