"""diffmas.env: the PettingZoo ParallelEnv over the in-process closed loop (docs/env.md)."""

from __future__ import annotations

import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

import numpy as np  # noqa: E402
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

import diffmas  # noqa: E402
from diffmas.env import builtin_policy, parallel_env  # noqa: E402

SCENARIO = "scenarios/paper/grouping-2x2-mobile.toml"
SHORT = ["duration=1.0"]
LOSSY = ['comm.loss.model="bernoulli"', "comm.loss.p=0.3"]


@pytest.mark.parametrize("observe", ["cell", "mesh"])
def test_parallel_api(observe: str) -> None:
    parallel_api_test(parallel_env(SCENARIO, set=SHORT, observe=observe), num_cycles=10)


def test_parallel_seed() -> None:
    parallel_seed_test(lambda: parallel_env(SCENARIO, set=[*SHORT, *LOSSY]), num_cycles=10)


@pytest.mark.parametrize("extra", [[], LOSSY], ids=["broadcast", "lossy"])
def test_builtin_policy_equals_the_inprocess_run(extra: list[str]) -> None:
    sets = [*SHORT, *extra]
    env = parallel_env(SCENARIO, set=sets, seed=5)
    obs, _ = env.reset()
    policy = builtin_policy(env)
    steps = 0
    while env.agents:
        obs, _r, _te, truncs, _i = env.step(policy(obs))
        steps += 1
    assert all(truncs.values())
    got = env.result()
    ref = diffmas.run(diffmas.load_scenario(SCENARIO, set=sets, seed=5), inprocess=True)
    assert steps == 3  # ticks at 0.4, 0.6, 0.8 s
    np.testing.assert_allclose(got.t, ref.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.P, ref.P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.positions, ref.positions, rtol=0, atol=1e-9)
    assert got.P_max == pytest.approx(ref.P_max, abs=1e-9)
    if extra:
        assert got.comm["dropped"] == ref.comm["dropped"] > 0


def _without_wall(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k != "wall_s"}


def test_full_builtin_policy_gives_the_run_s_metrics() -> None:
    sets = [*SHORT, *LOSSY]
    env = parallel_env(SCENARIO, set=sets)
    obs, _ = env.reset()
    policy = builtin_policy(env, full=True)
    while env.agents:
        obs, *_ = env.step(policy(obs))
    ref = diffmas.run(diffmas.load_scenario(SCENARIO, set=sets), inprocess=True)
    assert _without_wall(env.result().metrics) == _without_wall(ref.metrics)


def test_reward_is_minus_delta_p_and_the_same_for_every_robot() -> None:
    env = parallel_env(SCENARIO, set=SHORT)
    obs, _ = env.reset(seed=1)
    assert env.agents == ["robot_0", "robot_1", "robot_2", "robot_3"]
    P0 = env._plant.core.total_pollution()  # type: ignore[union-attr]
    _, rewards, _, _, infos = env.step({a: np.array([0.0, 0.0, 1.0]) for a in env.agents})
    assert len(set(rewards.values())) == 1
    assert rewards["robot_0"] == pytest.approx(-(infos["robot_0"]["P"] - P0))
    space = env.observation_space("robot_0")
    assert space["readings"].shape == (env.m,) and space["neighbour_ids"].shape == (3,)


def test_cell_observation_masks_the_readings_outside_the_cell() -> None:
    env = parallel_env(SCENARIO, set=SHORT, observe="cell")
    obs, _ = env.reset()
    o = obs["robot_0"]
    assert 0 < o["readings_mask"].sum() < env.m
    assert np.all(o["readings"][o["readings_mask"] == 0] == 0)
    assert o["neighbour_mask"].sum() == 3  # broadcast: it hears everyone


def test_bad_action_raises() -> None:
    from diffmas.agents.controller import ControllerFault

    env = parallel_env(SCENARIO, set=SHORT)
    env.reset()
    with pytest.raises(ControllerFault, match="non-finite"):
        env.step({a: np.array([np.nan, 0.0, 0.0]) for a in env.agents})


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="reward"):
        parallel_env(SCENARIO, set=SHORT, reward="nope")
    with pytest.raises(ValueError, match="observe"):
        parallel_env(SCENARIO, set=SHORT, observe="all")  # type: ignore[arg-type]


def test_4x4_lossy_equals_the_inprocess_run() -> None:
    scenario = "scenarios/paper/grouping-4x4-mobile.toml"
    sets = [*SHORT, *LOSSY]
    env = parallel_env(scenario, set=sets)
    obs, _ = env.reset()
    policy = builtin_policy(env)
    while env.agents:
        obs, *_ = env.step(policy(obs))
    got = env.result()
    ref = diffmas.run(diffmas.load_scenario(scenario, set=sets), inprocess=True)
    np.testing.assert_allclose(got.P, ref.P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.positions, ref.positions, rtol=0, atol=1e-9)


def test_without_the_extra_the_import_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib
    import sys

    monkeypatch.setitem(sys.modules, "pettingzoo", None)  # an import of it raises ImportError
    monkeypatch.delitem(sys.modules, "diffmas.env", raising=False)
    with pytest.raises(ImportError, match=r"pip install 'diffmas\[env\]'"):
        importlib.import_module("diffmas.env")
    monkeypatch.delitem(sys.modules, "diffmas.env", raising=False)


@pytest.mark.parametrize("scenario, sets", [
    ("scenarios/comm/kill-4x4.toml", ["duration=1.0", "faults.kill=[{agent = 5, at = 0.6}]"]),
    ("scenarios/obstacles/static-three.toml", ["duration=0.6"]),
    ("scenarios/comm/range-9x9.toml", ["duration=0.8"]),
], ids=["kill", "obstacles", "range"])
def test_kills_obstacles_and_range_apply_as_in_runs(scenario: str, sets: list[str]) -> None:
    env = parallel_env(scenario, set=sets)
    obs, _ = env.reset()
    policy = builtin_policy(env, full=True)
    terminated = []
    while env.agents:
        obs, _r, terms, _tr, _i = env.step(policy(obs))
        terminated += [a for a, t in terms.items() if t]
    ref = diffmas.run(env.scenario, inprocess=True)
    assert _without_wall(env.result().metrics) == _without_wall(ref.metrics)
    assert terminated == (["robot_5"] if "kill" in scenario else [])
