"""diffmas.controllers.Cvt: the built-in law as a building block, on the observations of real runs.

With no override it decides what :class:`diffmas.agents.control.CvtController` decides, bit
for bit (and, in the paper's configuration, what the law's formulas of docs/model.md give);
a subclass overriding one step changes that step's output and nothing else; wrapping
(``super().decide`` then a changed Action) works the same way.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any
from unittest.mock import patch

import numpy as np
import pytest

from diffmas.agents.control import CvtController
from diffmas.controllers import Action, Cell, ControlParams, Cvt, Info, Observation
from diffmas.runs.assembly import Assembly, assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.controllers import controller_info
from diffmas.scenario.root import load_scenario
from examples.controllers.near_boost import NearBoost

RUNS = {
    "broadcast": ("scenarios/paper/grouping-2x2-mobile.toml", ["duration=1.0"]),
    "static": ("scenarios/paper/grouping-2x2-static.toml", ["duration=0.8"]),
    "polygon": ("scenarios/paper/grouping-2x2-mobile.toml", ["duration=1.0", 'agents.cell="polygon"']),
    "avoidance": ("scenarios/obstacles/static-three.toml", ["duration=0.6"]),
    "range": ("scenarios/comm/range-9x9.toml", ["duration=0.8", 'agents.cell="polygon"']),
}
"""The law's branches: discrete and polygon cells, static, avoidance on, range-limited search."""


@pytest.fixture(scope="module")
def recorded() -> dict[str, tuple[Assembly, list[tuple[Observation, Action]]]]:
    """Per run, its assembly and every (observation, decision) of the built-in law in it."""
    out = {}
    law = CvtController.decide
    for name, (path, overrides) in RUNS.items():
        a = assemble(load_scenario(path, [*overrides, "recorder.enabled=false"]))
        calls: list[tuple[Observation, Action]] = []

        def law_rec(self: CvtController, obs: Observation, calls: list[tuple[Observation, Action]] = calls) -> Action:
            action = law(self, obs)
            calls.append((obs, action))
            return action

        with patch.object(CvtController, "decide", law_rec):
            run_inprocess(a)
        assert calls, name
        out[name] = (a, calls)
    return out


def bits(action: Action) -> tuple[Any, ...]:
    """Every field of ``action``, to the bit (and the type of its accel)."""
    cell = b"" if action.cell is None else np.asarray(action.cell).tobytes()
    target = None if action.target is None else tuple(float(v).hex() for v in action.target)
    return (type(action.accel), np.asarray(action.accel, dtype=float).tobytes(), float(action.spray).hex(), target,
            cell, action.cell_size, float(action.radius).hex(), action.certified)


def builtin(a: Assembly) -> dict[int, CvtController]:
    return {i: CvtController(a.control, controller_info(a, i)) for i in range(a.n_agents)}


def variants(a: Assembly, cls: type[Cvt], params: dict[str, Any] | None = None) -> dict[int, Cvt]:
    return {i: cls(params or {}, controller_info(a, i)) for i in range(a.n_agents)}


def test_cvt_with_no_override_is_the_builtin_law_bit_for_bit(recorded):
    for name, (a, calls) in recorded.items():
        ours, theirs = variants(a, Cvt), builtin(a)
        assert ours[0].params == a.control, name
        for obs, during in calls:
            want = bits(during)
            assert bits(theirs[obs.id].decide(obs)) == want, name
            assert bits(ours[obs.id].decide(obs)) == want, name


def test_in_the_paper_configuration_it_is_the_law_as_written(recorded):
    """Broadcast, discrete cells, no avoidance: spray = k_pr · mean(readings in the cell), ≥ 0;
    c the cell's centroid weighted by the readings clipped at 0; a = k_p (c − p) − k_v v."""
    a, calls = recorded["broadcast"]
    k = a.control
    ctl = variants(a, Cvt)
    for obs, _ in calls:
        got = ctl[obs.id].decide(obs)
        assert got.cell is not None
        inside = obs.readings[got.cell]
        assert got.spray == (k.spray_gain * max(float(inside.sum()) / len(inside), 0.0) if len(inside) else 0.0)
        w = np.maximum(inside, 0.0)
        c = (w @ obs.sensors[got.cell]) / w.sum() if w.sum() > 0 else obs.position
        assert got.target == (float(c[0]), float(c[1]))
        assert np.array_equal(np.asarray(got.accel), k.kp * (c - obs.position) - k.kv * obs.velocity)


class DoubleSpray(Cvt):
    def spray(self, obs: Observation, cell: Cell) -> float:
        return 2.0 * super().spray(obs, cell)


class Eastward(Cvt):
    def target(self, obs: Observation, cell: Cell) -> tuple[float, float]:
        tx, ty = super().target(obs, cell)
        return tx + 0.01, ty


class Braked(Cvt):
    def accel(self, obs: Observation, target: tuple[float, float]) -> tuple[float, float] | np.ndarray:
        ax, ay = super().accel(obs, target)
        return 0.5 * ax, 0.5 * ay


class Quiet(Cvt):
    """Wrapping: the built-in decision, its spray dropped."""

    def decide(self, obs: Observation) -> Action:
        return dataclasses.replace(super().decide(obs), spray=0.0)


def _changed(before: Action, after: Action) -> set[str]:
    names = ("type", "accel", "spray", "target", "cell", "cell_size", "radius", "certified")
    return {n for n, x, y in zip(names, bits(before), bits(after)) if x != y} - {"type"}


def test_a_subclass_overriding_one_step_changes_only_that_output(recorded):
    a, calls = recorded["broadcast"]
    k = a.control
    plain = variants(a, Cvt)
    spray, east, braked, quiet = (variants(a, c) for c in (DoubleSpray, Eastward, Braked, Quiet))
    seen: dict[str, set[str]] = {"spray": set(), "target": set(), "accel": set(), "quiet": set()}
    for obs, _ in calls:
        want = plain[obs.id].decide(obs)
        (wx, wy) = want.accel
        for what, ctl in (("spray", spray), ("target", east), ("accel", braked), ("quiet", quiet)):
            got = ctl[obs.id].decide(obs)
            seen[what] |= _changed(want, got)
            if what == "spray":
                assert got.spray == 2.0 * want.spray
            elif what == "target":
                assert want.target is not None and got.target == (want.target[0] + 0.01, want.target[1])
                px, vx = float(obs.position[0]), float(obs.velocity[0])
                assert got.accel[0] == k.kp * (got.target[0] - px) - k.kv * vx and got.accel[1] == wy
            elif what == "accel":
                assert tuple(got.accel) == (0.5 * wx, 0.5 * wy)
            else:
                assert got.spray == 0.0
    # the target moves the acceleration it steers by, and nothing else
    assert seen == {"spray": {"spray"}, "target": {"target", "accel"}, "accel": {"accel"}, "quiet": {"spray"}}


def test_the_example_boosts_the_spray_and_only_the_spray(recorded):
    for name in ("broadcast", "avoidance"):
        a, calls = recorded[name]
        plain = variants(a, Cvt)
        always = variants(a, NearBoost, {"boost": 3.0, "near": 2.0})
        never = variants(a, NearBoost, {"near": 0.0})
        sprayed = False
        for obs, _ in calls:
            want = plain[obs.id].decide(obs)
            got = always[obs.id].decide(obs)
            assert bits(dataclasses.replace(got, spray=want.spray)) == bits(want), name
            assert got.spray == 3.0 * want.spray
            sprayed |= want.spray > 0
            assert bits(never[obs.id].decide(obs)) == bits(want)
        assert sprayed, name


def test_controller_params_are_the_subclass_defaults_and_nothing_else():
    info = Info(id=0, n_robots=1, domain=((0.0, 0.0), (1.0, 1.0)), control_period=0.1, body_radius=0.01,
                rng=np.random.default_rng(0), mobile=False)
    assert NearBoost({"near": 0.1}, info).options == {"boost": 2.0, "near": 0.1}
    with pytest.raises(ValueError, match=r"unknown controller_params \['gain'\]; known: \['boost', 'near'\]"):
        NearBoost({"gain": 1.0}, info)
    with pytest.raises(ValueError, match="unknown controller_params"):
        Cvt({"kp": 1.0}, info)
    # Without a scenario (info.law None): the law's defaults, with info's mobility and period.
    law = Cvt({}, info).params
    assert law == ControlParams(mobile=False, comm=dataclasses.replace(law.comm, period=0.1))
    assert law.comm.period == 0.1 and isinstance(Cvt.defaults, MappingProxyType)
