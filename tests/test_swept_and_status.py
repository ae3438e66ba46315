"""Swept collision / arrival tests (a step's straight segment, not only its end point) and
the episode status they lead to (a destroyed wingman, a leader collision, leaving the plane).

Scenarios are placed exactly with `SwarmEnv.reset(scenario=...)` (tests/placement.py) with
the units of /work/shared/reference/units-and-geometry.md (metres, rad CCW from +x, m/s, y
up); kinematics and geometry helpers: tests/test_kinematics_geometry.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmctl.config import TERMS
from swarmctl.env import OUTCOMES
from tests.placement import act, make_env, scenario, state_of, uav

REL = 1e-9
OBS = TERMS.index("obs")
GOAL = TERMS.index("goal")


def outcome_name(res) -> str:
    assert res.episodes is not None and len(res.episodes) == 1
    return OUTCOMES[int(res.episodes.outcome[0])]


# ----------------------------------------------------------------------------- swept tests


@pytest.mark.parametrize("obstacle_y", [4000.0, 4150.0])
def test_swept_collision_leader_jumps_over_obstacle(obstacle_y):
    """200 m/s x 5 s = 1000 m: both endpoints 500 m (or more) from the centre, the path crosses it."""
    env = make_env(dt=5.0)
    ob = (5500.0, obstacle_y, 200.0)
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 200.0), [uav(5000, 2000, 0.0, 100.0)], obstacles=[ob]))
    # Preconditions by hand: start and end outside the disk, closest approach inside.
    start, end = np.array([5000.0, 4000.0]), np.array([6000.0, 4000.0])
    assert np.linalg.norm(start - ob[:2]) > 200.0 and np.linalg.norm(end - ob[:2]) > 200.0
    assert abs(obstacle_y - 4000.0) < 200.0
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert res.done[0] and not res.truncated[0]
    assert res.terminated[0].all()
    assert outcome_name(res) == "leader_collision"
    assert res.terms[0, 0, OBS] == -500.0  # P1
    assert not env.alive[0, 0]
    assert int(res.episodes.collisions[0]) == 1


def test_no_collision_when_closest_approach_outside_radius():
    env = make_env(dt=5.0)
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 200.0), [uav(5000, 2000, 0.0, 100.0)], obstacles=[(5500.0, 4250.0, 200.0)]))
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert not res.done[0]
    assert env.alive[0].all()
    assert res.terms[0, 0, OBS] != -500.0


def test_swept_collision_wingman_jumps_over_obstacle():
    env = make_env(dt=5.0)
    env.reset(scenario=scenario(uav(2000, 6000, 0.0, 100.0), [uav(5000, 2000, 0.0, 200.0)], obstacles=[(5500.0, 2100.0, 200.0)]))
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert not res.done[0]
    assert not env.alive[0, 1] and env.alive[0, 0]
    assert res.terminated[0].tolist() == [False, True]
    assert res.terms[0, 1, OBS] == -1500.0  # the wingman's P1 (deviation 35)


@pytest.mark.parametrize("goal_y", [4000.0, 4300.0])
def test_swept_arrival_leader_crosses_goal_circle(goal_y):
    env = make_env(dt=5.0)
    goal = (5500.0, goal_y)
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 200.0), [uav(1000, 2000, 0.0, 100.0)], goal=goal))
    for p in ([5000.0, 4000.0], [6000.0, 4000.0]):
        assert np.linalg.norm(np.array(p) - goal) > 400.0
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert env.arrived[0, 0] and env.arrive_step[0, 0] == 1
    assert res.terms[0, 0, GOAL] == 2000.0  # P of the leader on the arrival step
    assert not res.done[0]  # the wingman has not arrived yet
    assert res.next_obs[0, 0, 9] == 1.0  # win flag
    # Holding: the leader no longer moves, whatever its action.
    held = state_of(env, 0)
    env.step(act((1.0, 1.0), (0.0, 0.0)))
    assert state_of(env, 0) == pytest.approx(held, rel=REL)


def test_swept_arrival_wingman_crosses_goal_circle():
    env = make_env(dt=5.0)
    goal = (5500.0, 4000.0)
    env.reset(scenario=scenario(uav(2000, 6000, 0.0, 100.0), [uav(5000, 3700, 0.0, 200.0)], goal=goal))
    for p in ([5000.0, 3700.0], [6000.0, 3700.0]):
        assert np.linalg.norm(np.array(p) - goal) > 400.0
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert env.arrived[0].tolist() == [False, True]
    assert res.terms[0, 1, GOAL] == 1000.0  # P of the wingman
    assert not res.done[0] and not res.terminated[0].any()
    held = state_of(env, 1)
    res = env.step(act((0.0, 0.0), (1.0, -1.0)))
    assert state_of(env, 1) == pytest.approx(held, rel=REL)
    assert res.valid[0].all()  # holding UAVs are still in the episode


def test_no_arrival_when_path_stays_outside_goal_circle():
    env = make_env(dt=5.0)
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 200.0), [uav(1000, 2000, 0.0, 100.0)], goal=(5500.0, 4450.0)))
    env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert not env.arrived[0].any()


def test_collision_takes_precedence_over_arrival_in_same_step():
    env = make_env(dt=5.0)
    env.reset(
        scenario=scenario(
            uav(5000, 4000, 0.0, 200.0), [uav(1000, 2000, 0.0, 100.0)], goal=(5900.0, 4000.0), obstacles=[(5400.0, 4000.0, 150.0)]
        )
    )
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert outcome_name(res) == "leader_collision"
    assert not env.arrived[0, 0]


# ----------------------------------------------------------------------------- episode status


def test_wingman_destroyed_leaves_episode_and_spoils_success():
    env = make_env()
    env.reset(
        scenario=scenario(
            uav(5000, 4000, 0.0, 150.0), [uav(5000, 2000, 0.0, 200.0)], goal=(5600.0, 4000.0), obstacles=[(5300.0, 2000.0, 200.0)]
        )
    )
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))  # wingman to (5200, 2000): 100 m from the centre
    assert env.alive[0].tolist() == [True, False]
    assert res.terminated[0].tolist() == [False, True]
    assert not res.done[0]
    assert res.terms[0, 1, OBS] == -1500.0  # the wingman's P1 (deviation 35)
    wing_pos = env.pos[0, 1].copy()
    res = env.step(act((0.0, 0.0), (1.0, 1.0)))  # leader to (5300, 4000): arrives (300 m)
    np.testing.assert_array_equal(env.pos[0, 1], wing_pos)  # the lost wingman does not move
    assert not res.valid[0, 1]
    assert res.done[0]  # leader arrived and no surviving wingman is pending
    assert not res.episodes.success[0]
    assert outcome_name(res) != "success"
    assert int(res.episodes.collisions[0]) == 1
    assert int(res.episodes.wingmen_lost[0]) == 1
    assert int(res.episodes.wingmen_arrived[0]) == 0


def test_leader_collision_ends_episode():
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 150.0), [uav(5000, 2000, 0.0, 150.0)], obstacles=[(5300.0, 4000.0, 200.0)]))
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))  # leader to (5150, 4000): 150 m < 200 m
    assert res.done[0] and res.terminated[0].all() and not res.truncated[0]
    assert outcome_name(res) == "leader_collision"
    assert res.terms[0, 0, OBS] == -500.0
    assert int(res.episodes.steps[0]) == 1
    # Not auto-reset: the finished episode stays put.
    frozen = [state_of(env, i) for i in range(2)]
    res = env.step(act((1.0, 1.0), (1.0, 1.0)))
    assert [state_of(env, i) for i in range(2)] == frozen
    assert not res.valid[0].any()


def test_leader_collision_auto_reset_restores_placement():
    env = make_env(auto_reset=True)
    sc = scenario(uav(5000, 4000, 0.0, 150.0), [uav(5000, 2000, 0.0, 150.0)], obstacles=[(5300.0, 4000.0, 200.0)])
    env.reset(scenario=sc)
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert res.done[0]
    assert res.next_obs[0, 0, 0] == pytest.approx(2.0 * 5150.0 / 10000.0 - 1.0, rel=1e-6)
    assert env.pos[0, 0].tolist() == [5000.0, 4000.0]
    assert env.t[0] == 0


def test_leader_leaving_plane_ends_episode():
    env = make_env()
    env.reset(scenario=scenario(uav(9950, 4000, 0.0, 100.0), [uav(5000, 2000, 0.0, 150.0)]))
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert res.done[0] and res.terminated[0].all()
    assert outcome_name(res) == "leader_out_of_bounds"
    assert not env.alive[0, 0]
    assert int(res.episodes.collisions[0]) == 0


@pytest.mark.parametrize("where", ["left", "right", "bottom", "top"])
def test_wingman_leaving_plane_is_lost(where):
    x, y, h = {"left": (50, 2000, math.pi), "right": (9950, 2000, 0.0), "bottom": (5000, 50, -math.pi / 2), "top": (5000, 7950, math.pi / 2)}[where]
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 4000, 0.0, 150.0), [uav(x, y, h, 100.0)]))
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert env.alive[0].tolist() == [True, False]
    assert res.terminated[0].tolist() == [False, True]
    assert not res.done[0]
    res = env.step(act((0.0, 0.0), (0.0, 0.0)))
    assert not res.valid[0, 1] and not res.terminated[0, 1] and not res.done[0]
