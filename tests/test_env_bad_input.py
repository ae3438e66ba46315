"""Bad input to the env: actions of the wrong shape or not finite, and placements
(`SwarmEnv.reset(scenario=...)`) with missing, non-numeric or impossible fields, each refused
with an error that names the field and leaves the env as it was."""

from __future__ import annotations

import re

import numpy as np
import pytest

from swarmctl.errors import ActionError, ScenarioError
from tests.placement import make_env, scenario, state_of, uav


@pytest.mark.parametrize(
    "actions",
    [
        np.zeros((1, 2)),
        np.zeros((1, 3, 2)),
        np.zeros((1, 2, 3)),
        np.zeros((2, 2, 2)),
        np.zeros((2, 2)),
    ],
)
def test_wrong_action_shape_raises(actions):
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000), [uav(4700, 4000)]))
    with pytest.raises(ActionError, match="shape"):
        env.step(actions)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(bad):
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000), [uav(4700, 4000)]))
    a = np.zeros((1, 2, 2))
    a[0, 1, 0] = bad
    before = [state_of(env, i) for i in range(2)]
    with pytest.raises(ActionError):
        env.step(a)
    assert [state_of(env, i) for i in range(2)] == before  # nothing moved


def _valid_scenario():
    return scenario(uav(5000, 4000, 0.0, 150.0), [uav(4700, 4000, 0.0, 150.0)], obstacles=[(6500.0, 4000.0, 200.0)])


def _without(d, *path):
    d = {**d, "leader": dict(d["leader"]), "wingmen": [dict(w) for w in d["wingmen"]], "goal": dict(d["goal"])}
    node = d
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return d


@pytest.mark.parametrize(
    "path, names",
    [
        (("goal",), ["goal"]),
        (("obstacles",), ["obstacles"]),
        (("leader",), ["leader"]),
        (("wingmen",), ["wingmen"]),
        (("leader", "speed"), ["scenario.leader", "speed"]),
        (("leader", "heading"), ["scenario.leader", "heading"]),
        (("wingmen", 0, "x"), ["scenario.wingmen[0]", "'x'"]),
        (("goal", "y"), ["scenario.goal", "'y'"]),
    ],
)
def test_scenario_missing_field(path, names):
    env = make_env()
    with pytest.raises(ScenarioError) as err:
        env.reset(scenario=_without(_valid_scenario(), *path))
    for name in names:
        assert name in str(err.value)


def test_scenario_obstacle_missing_radius():
    sc = _valid_scenario()
    del sc["obstacles"][0]["radius"]
    with pytest.raises(ScenarioError, match=re.escape("scenario.obstacles[0]")) as err:
        make_env().reset(scenario=sc)
    assert "radius" in str(err.value)


@pytest.mark.parametrize("who, where", [("leader", "scenario.leader"), ("wingman", "scenario.wingmen[0]")])
def test_scenario_uav_inside_obstacle(who, where):
    sc = _valid_scenario()
    target = sc["leader"] if who == "leader" else sc["wingmen"][0]
    target["x"], target["y"] = 6550.0, 4050.0  # 70.7 m from the centre of a 200 m zone
    with pytest.raises(ScenarioError, match=re.escape(where)) as err:
        make_env().reset(scenario=sc)
    assert "obstacles[0]" in str(err.value)


@pytest.mark.parametrize(
    "who, speed, where",
    [
        ("leader", 250.0, "scenario.leader.speed"),
        ("leader", 99.0, "scenario.leader.speed"),
        ("wingman", 501.0, "scenario.wingmen[0].speed"),
        ("wingman", 50.0, "scenario.wingmen[0].speed"),
    ],
)
def test_scenario_speed_outside_role_range(who, speed, where):
    sc = _valid_scenario()
    (sc["leader"] if who == "leader" else sc["wingmen"][0])["speed"] = speed
    with pytest.raises(ScenarioError, match=re.escape(where)):
        make_env().reset(scenario=sc)


def test_scenario_speed_at_role_limits_is_accepted():
    sc = _valid_scenario()
    sc["leader"]["speed"], sc["wingmen"][0]["speed"] = 200.0, 500.0
    make_env().reset(scenario=sc)
    sc["leader"]["speed"], sc["wingmen"][0]["speed"] = 100.0, 100.0
    make_env().reset(scenario=sc)


@pytest.mark.parametrize("count", [0, 2, 3])
def test_scenario_wrong_wingmen_count(count):
    sc = _valid_scenario()
    sc["wingmen"] = [uav(4700, 3000 + 100 * i) for i in range(count)]
    with pytest.raises(ScenarioError, match=re.escape("scenario.wingmen")):
        make_env().reset(scenario=sc)


def test_scenario_non_numeric_field():
    sc = _valid_scenario()
    sc["leader"]["x"] = "far"
    with pytest.raises(ScenarioError, match=re.escape("scenario.leader.x")):
        make_env().reset(scenario=sc)
