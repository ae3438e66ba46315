"""Table 3 metrics on scripted trajectories whose values can be worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from swarmctl.env import OUTCOMES
from tests.helpers import make_env
from tests.placement import scenario, uav


def run_episode(env, action):
    """Step one placed episode with a constant action (1, N, 2) until it ends; return its record."""
    for _ in range(5000):
        res = env.step(action)
        if res.done[0]:
            return res.episodes, res
    raise AssertionError("episode did not end")


def test_straight_line_in_formation():
    # Leader flies straight at the goal, the wingman sits exactly in its slot Q1 = L + (300, 0).
    env = make_env()
    env.reset(
        scenario=scenario(uav(5000, 4000), [uav(5300, 4000)], goal=(8000, 4000), obstacles=())
    )
    rec, res = run_episode(env, np.zeros((1, 2, 2)))
    # Wingman enters the 400 m goal circle (x >= 7600) at step 16 (x = 7700), the leader at
    # step 18 (x = 7700): 2 steps apart < T_max = 10 -> success at step 18.
    assert OUTCOMES[rec.outcome[0]] == "success" and rec.success[0]
    assert rec.steps[0] == 18 and rec.wingmen_arrived[0] == 1 and rec.collisions[0] == 0
    # In formation (|P - Q| <= 150 m) for steps 1..17: the wingman holds at 7700 from step 16,
    # the slot runs ahead with the leader (d = 0, 0, 150 at steps 15-17, then 300 at 18).
    assert rec.fkr[0] == pytest.approx(17 / 18)
    assert rec.fkr_leader_distance[0] == 1.0  # within 500 m of the leader throughout
    assert rec.path_length[0] == pytest.approx((18 * 150.0 + 16 * 150.0) / 2)  # J_S mean over UAVs, m
    assert rec.energy[0] == 0.0 and rec.abruptness[0] == 0.0
    # reward bookkeeping: arrival pays P and reachstep 200 - 20 * 2, termination P2 - t
    assert rec.terms_leader[0, 8] == pytest.approx(1500.0 - 18)
    assert rec.terms_leader[0, 7] == pytest.approx(200.0 - 20 * 2)
    assert rec.terms_wingmen[0, 2] == pytest.approx(1000.0)


@pytest.mark.parametrize("turn, abrupt", [(1.0, True), (0.5, False)])
def test_circling_until_timeout(turn, abrupt):
    # Both UAVs circle at constant turn rate far from the goal until the 20-step time limit.
    env = make_env(max_steps=20, auto_reset=False)
    env.reset(
        scenario=scenario(uav(5000, 4000), [uav(5000, 3000, speed=200)], goal=(9500, 7500), obstacles=())
    )
    # leader turns at turn * 0.6 rad/s, the wingman at (turn / 2) * 1.2 rad/s: the same rate
    rec, _ = run_episode(env, np.array([[[0.0, turn], [0.0, turn / 2]]]))
    assert OUTCOMES[rec.outcome[0]] == "timeout" and rec.steps[0] == 20
    # J_C: |a| + |omega| per step in normalised units, mean over the two UAVs
    assert rec.energy[0] == pytest.approx(20 * (turn + turn / 2) / 2)
    # J_A: steps whose heading change exceeds pi/6 (0.6 rad > 0.524 rad; 0.3 rad is not)
    assert rec.abruptness[0] == (20.0 if abrupt else 0.0)
    assert rec.path_length[0] == pytest.approx(20 * (150.0 + 200.0) / 2)
    # Euler steps of length L = v dt turning theta = omega dt each: the vertices lie on the
    # circle of radius L / (2 sin(theta / 2)) centred at p0 + (L / 2, L / (2 tan(theta / 2))).
    half = 0.6 * turn / 2
    centre = np.array([5000.0 + 75.0, 4000.0 + 75.0 / np.tan(half)])
    assert not np.allclose(env.pos[0, 0], [5000.0, 4000.0])
    assert np.linalg.norm(env.pos[0, 0] - centre) == pytest.approx(75.0 / np.sin(half), rel=1e-12)


def test_collisions_are_counted_per_uav():
    env = make_env()
    env.reset(
        scenario=scenario(
            uav(5000, 4000), [uav(5000, 5000, speed=400)], goal=(5000, 7000),
            obstacles=((5300, 5000, 200), (5400, 4000, 200)),
        )
    )
    rec, res = run_episode(env, np.zeros((1, 2, 2)))
    # wingman destroyed at step 1 (swept from 5000 to 5400 through the zone at 5300)
    # leader reaches the second zone's rim (x = 5200) at step 2 -> leader collision ends it
    assert OUTCOMES[rec.outcome[0]] == "leader_collision"
    assert rec.collisions[0] == 2 and rec.wingmen_lost[0] == 1 and rec.steps[0] == 2
    assert rec.fkr[0] == 0.0


@pytest.mark.parametrize(
    "wingman_x, window, outcome, gap",
    [(4100.0, 10.0, "success", 6.0), (3300.0, 10.0, "wingmen_late", None), (4100.0, 1.0, "wingmen_late", None)],
)
def test_arrival_window_is_a_time(wingman_x, window, outcome, gap):
    # dt = 0.1 s: the leader enters the goal circle at step 174; a wingman 900 m behind at the
    # same speed arrives 6 s (60 steps) later -- inside T_max = 10 s, outside a 1 s window.
    env = make_env(dt=0.1, arrival_window=window)
    env.reset(
        scenario=scenario(uav(5000, 4000), [uav(wingman_x, 4000)], goal=(8000, 4000), obstacles=())
    )
    rec, _ = run_episode(env, np.zeros((1, 2, 2)))
    assert OUTCOMES[rec.outcome[0]] == outcome
    if gap is None:
        assert np.isnan(rec.arrival_gap[0]) or rec.arrival_gap[0] >= window
        assert rec.steps[0] == 174 + round(window / 0.1)  # the window closes T_max after the leader
    else:
        assert rec.arrival_gap[0] == pytest.approx(gap) and rec.steps[0] == 234
