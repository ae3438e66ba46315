"""The PettingZoo ParallelEnv edge: API compliance, exact placement, per-agent infos."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from swarmctl.env import parallel_env
from swarmctl.env.pettingzoo import LEADER_TERMS, WINGMAN_TERMS
from swarmctl.errors import ActionError, ConfigError, ScenarioError
from tests.helpers import LINE, scenario


@pytest.mark.parametrize("wingmen", [1, 2, 4])
def test_parallel_api_test_passes_without_warnings(wingmen):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any API warning fails the test
        parallel_api_test(parallel_env(wingmen=wingmen), num_cycles=500)


@pytest.mark.parametrize("shield", [0.0, 2.0])
def test_parallel_api_test_random_scenario_many_obstacles(shield):
    parallel_api_test(parallel_env(wingmen=2, scenario="random", obstacles=10, dt=0.1, shield_horizon=shield), num_cycles=300)


def test_agents_and_spaces():
    env = parallel_env(wingmen=3)
    assert env.possible_agents == ["leader", "wingman_1", "wingman_2", "wingman_3"]
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.agents)
    for agent in env.agents:
        assert env.observation_space(agent).contains(obs[agent])
        assert env.action_space(agent).shape == (2,)
    assert env.state().shape == (60,) and env.state_space.contains(env.state())  # 4 UAVs x 15 ("relative-tgo-plan-ttc")


def test_training_defaults_unless_overridden():
    assert parallel_env().core.cfg.dt == 1.0
    assert parallel_env(dt=0.1).core.cfg.dt == 0.1
    with pytest.raises(ConfigError):
        parallel_env(not_a_field=3)


def test_placed_scenario_steps_exactly_per_eq2():
    env = parallel_env(wingmen=1)
    _, infos = env.reset(seed=0, options={"scenario": LINE})
    assert infos["leader"]["x"] == 5000.0 and infos["wingman_1"]["x"] == 4700.0
    _, _, _, _, infos = env.step({"leader": [1.0, 0.5], "wingman_1": [-0.5, -1.0]})
    lead, wing = infos["leader"], infos["wingman_1"]
    # x += v cos(psi) dt with the old speed and heading; v += a dt; psi += omega dt
    assert (lead["x"], lead["y"]) == (5150.0, 4000.0)
    assert lead["speed"] == 150.0 + 3.0 and lead["heading"] == pytest.approx(0.3, abs=1e-15)
    assert (wing["x"], wing["y"]) == (4850.0, 4000.0)
    assert wing["speed"] == 150.0 - 4.0 and wing["heading"] == pytest.approx(-1.2, abs=1e-15)
    _, _, _, _, infos = env.step({"leader": [0.0, 0.0], "wingman_1": [0.0, 0.0]})
    assert infos["leader"]["x"] == pytest.approx(5150.0 + 153.0 * math.cos(0.3), rel=1e-15)
    assert infos["leader"]["y"] == pytest.approx(4000.0 + 153.0 * math.sin(0.3), rel=1e-15)
    assert infos["wingman_1"]["y"] == pytest.approx(4000.0 + 146.0 * math.sin(-1.2), rel=1e-15)


def test_reward_terms_in_infos_match_the_paper():
    env = parallel_env(wingmen=1)
    env.reset(options={"scenario": LINE})
    _, rewards, _, _, infos = env.step({"leader": [1.0, 0.5], "wingman_1": [0.0, 0.0]})
    lt, wt = infos["leader"]["reward_terms"], infos["wingman_1"]["reward_terms"]
    assert tuple(lt) == LEADER_TERMS and tuple(wt) == WINGMAN_TERMS
    # Eq. (8): phi = 0.3 rad off the bearing to the goal (dead ahead): -C2 |phi|
    assert lt["goal"] == pytest.approx(-10 * 0.3) and wt["goal"] == 0.0
    # Eq. (9): slot Q1 = L + (300, 0) = (5450, 4000); wingman at 4850 -> d = 600 m
    g = math.exp(-(600.0**2) / (2 * 150.0**2))
    assert lt["follow"] == pytest.approx(300 * g) and wt["follow"] == pytest.approx(400 * g)
    # Eq. (16): t_go = d / (v cos phi)
    tgo_leader = 2850.0 / (153.0 * math.cos(0.3))
    tgo_wing = 3150.0 / 150.0
    assert wt["dtgo"] == pytest.approx(-100 * abs(tgo_wing - tgo_leader))
    assert lt["time_penalty"] == -0.6 and wt["time_penalty"] == -0.5
    # obstacle at 6500: leader 1350 m away > 3 R = 600 m -> no penalty
    assert lt["obs"] == 0.0 and lt["edge"] == 0.0
    # the reward is the weighted sum (Eq. 15 and the wingman formula) with the configured w
    weights = env.config.reward
    assert rewards["leader"] == pytest.approx(sum(v * getattr(weights.leader.weights, k) for k, v in lt.items()))
    assert rewards["wingman_1"] == pytest.approx(sum(v * getattr(weights.wingman.weights, k) for k, v in wt.items()))


def test_destroyed_wingman_leaves_agents():
    placed = scenario(
        wingmen=[{"x": 4700.0, "y": 5000.0, "heading": 0.0, "speed": 300.0}],
        obstacles=[{"x": 5000.0, "y": 5000.0, "radius": 200.0}, {"x": 6500.0, "y": 6500.0, "radius": 200.0}],
    )
    env = parallel_env(wingmen=1)
    env.reset(options={"scenario": placed})
    _, _, terms, truncs, infos = env.step({"leader": [0, 0], "wingman_1": [0, 0]})
    assert terms == {"leader": False, "wingman_1": True} and not any(truncs.values())
    assert infos["wingman_1"]["alive"] is False and infos["wingman_1"]["reward_terms"]["obs"] == -1500.0  # the wingman's P1 (deviation 35)
    assert env.agents == ["leader"]
    obs, _, _, _, _ = env.step({"leader": [0, 0]})
    assert set(obs) == {"leader"}


def test_episode_end_removes_everyone_and_reports_the_episode():
    env = parallel_env(wingmen=1, max_steps=4)
    env.reset(options={"scenario": scenario(obstacles=[])})
    for _ in range(4):
        _, _, terms, truncs, infos = env.step({a: [0.0, 0.0] for a in env.agents})
    assert all(truncs.values()) and env.agents == []
    assert infos["leader"]["episode"]["steps"] == 4
    with pytest.raises(RuntimeError):
        env.step({})


def test_bad_actions_and_scenarios():
    env = parallel_env(wingmen=1)
    env.reset()
    with pytest.raises(ActionError, match="shape"):
        env.step({"leader": [0.0, 0.0, 0.0]})
    with pytest.raises(ActionError, match="NaN"):
        env.step({"leader": [np.nan, 0.0]})
    with pytest.raises(ActionError, match="unknown agent"):
        env.step({"wingman_9": [0.0, 0.0]})
    bad = scenario()
    del bad["wingmen"][0]["speed"]
    with pytest.raises(ScenarioError, match=r"scenario\.wingmen\[0\]: missing field 'speed'"):
        env.reset(options={"scenario": bad})
    with pytest.raises(ScenarioError, match="inside"):
        env.reset(options={"scenario": scenario(obstacles=[{"x": 5000.0, "y": 4050.0, "radius": 200.0}])})
