"""agents.controller: the interface, its checks, the layers, and the built-in law behind it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from diffmas.agents.avoidance import AvoidParams, Sensed
from diffmas.agents.control import ControlParams, CvtController
from diffmas.agents.controller import (
    Action,
    ControllerFault,
    ControllerLoadError,
    ControllerSpec,
    Layers,
    Observation,
    act,
    build,
    load_factory,
)
from diffmas.plant.grid import Grid
from diffmas.world.voronoi import assign_all

SENSORS = Grid(30).nodes
READINGS = np.exp(-((SENSORS[:, 0] - 0.75) ** 2 + (SENSORS[:, 1] - 0.35) ** 2) / 0.01)


def _obs(position=(0.4, 0.5), velocity=(0.1, -0.2), ids=(1, 2), positions=((0.7, 0.5), (0.4, 0.2)),
         obstacles=(), tick=3, t=1.0) -> Observation:
    return Observation(t, tick, 0, np.array(position), np.array(velocity), SENSORS, READINGS,
                       np.array(ids, dtype=np.int64), np.array(positions, dtype=float).reshape(-1, 2),
                       np.array([0.8, 0.6][:len(ids)]), tuple(obstacles))


class Fixed:
    def __init__(self, action: object) -> None:
        self.action = action

    def decide(self, obs: Observation) -> object:
        return self.action


def test_the_builtin_controller_through_the_interface_is_its_law_bit_for_bit():
    owner = assign_all(SENSORS, np.array([[0.4, 0.5], [0.7, 0.5], [0.4, 0.2]]))
    for params in (ControlParams(spray_gain=20.0), ControlParams(spray_gain=20.0, mobile=False),
                   ControlParams(spray_gain=20.0, cell="polygon")):
        o = _obs()
        got = act(CvtController(params), o, Layers(mobile=params.mobile))
        want = CvtController(params).decide(o)
        assert got.accel == want.accel and got.spray == want.spray
        assert (got.action.target, got.action.cell_size, got.action.radius, got.action.certified) == (
            want.target, want.cell_size, want.radius, want.certified)
        assert np.array_equal(got.action.cell, want.cell)
        assert np.array_equal(got.action.cell, owner == 0) and got.action.cell_size == int((owner == 0).sum())
        # the held command and the spray, by the law's own operations (docs/model.md, Actuators)
        inside = READINGS[got.action.cell]
        assert got.spray == 20.0 * max(float(inside.sum()) / len(inside), 0.0)
        (tx, ty), (px, py), (vx, vy) = got.action.target, o.position.tolist(), o.velocity.tolist()
        assert got.accel == ((3.0 * (tx - px) - vx, 3.0 * (ty - py) - vy) if params.mobile else (0.0, 0.0))


def test_the_avoidance_layer_composes_with_any_controller():
    av = AvoidParams()
    vessel = Sensed("circle", np.array([0.5, 0.5]), radius=0.03, velocity=np.array([-0.4, 0.0]), moving=True)
    o = _obs(velocity=(0.2, 0.0), ids=(), positions=(), obstacles=(vessel,))
    still = Fixed(Action(accel=(0.0, 0.0), spray=1.0))
    plain = act(still, o, Layers())
    pushed = act(still, o, Layers(avoid=av))
    assert plain.accel == (0.0, 0.0) and pushed.accel[0] < 0.0  # pushed back from the oncoming vessel
    assert math.hypot(*pushed.accel) <= av.a_max + 1e-12 and pushed.spray == 1.0
    # the built-in law with avoidance: the layer composes with its action as with any other's
    params = ControlParams(spray_gain=20.0, avoid=av)
    got = act(CvtController(params), o, Layers(avoid=av))
    own = CvtController(params).decide(o)
    want = act(Fixed(own), o, Layers(avoid=av))
    assert got.accel == want.accel and got.unavoidable == want.unavoidable and got.spray == own.spray
    assert got.accel[0] < own.accel[0] and math.hypot(*got.accel) <= av.a_max + 1e-12


def test_an_immobile_swarm_holds_still_whatever_the_controller_says():
    got = act(Fixed(Action(accel=(3.0, -1.0), spray=2.0)), _obs(), Layers(mobile=False))
    assert got.accel == (0.0, 0.0) and got.spray == 2.0


class Raises:
    def decide(self, obs: Observation) -> Action:
        raise KeyError("boom")


@pytest.mark.parametrize("ctl, says", [
    (Raises(), "raised KeyError: 'boom'"),
    (Fixed(Action(accel=(math.inf, 0.0), spray=1.0)), "non-finite accel (inf, 0.0)"),
    (Fixed(Action(accel=np.array([0.0, math.nan]), spray=1.0)), "non-finite accel (0.0, nan)"),
    (Fixed(Action(accel=(0.0, 0.0), spray=-1.0)), "spray -1.0"),
    (Fixed(Action(accel=(0.0, 0.0), spray=math.nan)), "spray nan"),
    (Fixed(Action(accel=(0.0, 0.0, 1.0), spray=1.0)), "not 2 numbers"),
    (Fixed(Action(accel=("a", "b"), spray=1.0)), "not 2 numbers"),
    (Fixed((0.0, 0.0)), "returned a tuple, not an Action"),
    (Fixed(None), "returned a NoneType, not an Action"),
    (Fixed(Action(accel=(0.0, 0.0), spray=1.0, target=(math.nan, 0.0))), "non-finite target"),
    (Fixed(Action(accel=(0.0, 0.0), spray=1.0, cell=np.ones(3, dtype=bool))), "cell of shape (3,)"),
])
def test_a_bad_action_is_a_fault_naming_robot_tick_and_time(ctl, says):
    with pytest.raises(ControllerFault) as err:
        act(ctl, _obs(tick=4, t=1.2), Layers())
    assert str(err.value).startswith("robot 0, tick 4 (t = 1.2 s): controller ") and says in str(err.value)


def test_the_observation_names_its_neighbours_with_their_ages():
    n = _obs().neighbours
    assert sorted(n) == [1, 2]
    assert n[1].position.tolist() == [0.7, 0.5] and n[1].age == pytest.approx(0.2)
    assert n[2].age == pytest.approx(0.4)


def test_load_factory_names_what_failed():
    with pytest.raises(ControllerLoadError, match="cannot import 'no_such_module_x': ModuleNotFoundError"):
        load_factory("no_such_module_x:make")
    with pytest.raises(ControllerLoadError, match="has no attribute 'nope'"):
        load_factory("examples.controllers.hold:nope")
    with pytest.raises(ControllerLoadError, match="MODULE:CALLABLE"):
        load_factory("examples.controllers.hold")
    with pytest.raises(ControllerLoadError, match="not callable"):
        load_factory("examples.controllers.hold:DEFAULTS")
    factory = load_factory("examples.controllers.hold:hold")
    spec = ControllerSpec("examples.controllers.hold:hold", {"rate": -1.0})
    with pytest.raises(ControllerLoadError, match="raised ValueError: rate = -1.0"):
        build(factory, spec, None)  # type: ignore[arg-type]


def test_specs_per_robot_and_each_robot_its_own_stream():
    from diffmas.runs.assembly import assemble
    from diffmas.scenario.root import load_scenario

    s = load_scenario("scenarios/examples/mixed-4x4.toml", ["seed=5"])
    a = assemble(s)
    kinds = [spec.factory for spec in a.controllers]
    assert kinds.count(None) == 8 and kinds[0] == kinds[5] == "examples.controllers.gradient:climber"
    assert kinds[3] == "examples.controllers.hold:hold" and a.controllers[3].key == "agents.overrides[1].controller"
    assert a.controllers[0].params["spray_gain"] == 10.0
    from diffmas.scenario.controllers import controller_info

    draws = [controller_info(a, i).rng.standard_normal() for i in (0, 5, 0)]
    assert draws[0] == draws[2] != draws[1]
