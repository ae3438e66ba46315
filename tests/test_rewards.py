"""Reward terms of Section 3.3, Eq. (6)-(12), at hand-built states, each checked against the paper's formula.

Every expected value is computed here from the paper's equations (Hu et al., Symmetry 2025,
Section 3.3, Table 2 in metres: 1 px = 10 m), never by calling `swarmctl.env.rewards`.
Positions after a step come from Eq. (2) (explicit Euler) written out in `tests.paper_rewards.euler`.
Arrival, termination, dtgo and the weighted sum: tests/test_rewards_arrival.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmctl.config import load_config
from tests.paper_rewards import (C1, C2, C3, C4, C5, C6, D1, D2, D3, H, P, P1_ROLE, R_O, REL, S1, W, WINGMAN,
                                 euler, gauss, heading_error, make_env, scenario, slots, term, uav, zeros)


# ----------------------------------------------------------------------------- edge (Eq. 6)


def test_edge_single_boundary():
    env = make_env()
    env.reset(scenario=scenario(uav(150, 3850, math.pi / 2), [uav(9750, 2000, 0.0, 100.0)], goal=(5000, 4000)))
    res = env.step(zeros(2))
    xl, yl, _, _ = euler(150, 3850, math.pi / 2, 150)
    xw, yw, _, _ = euler(9750, 2000, 0.0, 100, role=WINGMAN)
    # Eq. (6): r_edge = C * sum_d max(0, (S - dist_d) / S), S = S1, C = C1 away from the goal.
    exp_leader = C1 * (max(0.0, (S1 - xl) / S1) + max(0.0, (S1 - (W - xl)) / S1) + max(0.0, (S1 - yl) / S1) + max(0.0, (S1 - (H - yl)) / S1))
    exp_wing = C1 * max(0.0, (S1 - (W - xw)) / S1)
    assert exp_leader == pytest.approx(-12.5, rel=1e-9)  # left edge 150 m away
    assert exp_wing == pytest.approx(-12.5, rel=1e-9)  # right edge 150 m away
    assert term(res, 0, "edge") == pytest.approx(exp_leader, rel=REL)
    assert term(res, 1, "edge") == pytest.approx(exp_wing, rel=REL)


def test_edge_zero_away_from_boundaries():
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000), [uav(4700, 4000)]))
    res = env.step(zeros(2))
    assert term(res, 0, "edge") == 0.0 and term(res, 1, "edge") == 0.0


def test_edge_threshold_and_coefficient_halve_inside_D2():
    goal = (500.0, 6000.0)
    env = make_env()
    # Leader ends at (60, 6000): d_G = 440 m (inside D2, outside D1). Wingman ends at (150, 6300):
    # d_G = 461 m, 150 m from the left edge: penalised with S1 = 200 m, not with S1/2 = 100 m.
    env.reset(scenario=scenario(uav(60, 5850, math.pi / 2), [uav(150, 6450, -math.pi / 2)], goal=goal))
    res = env.step(zeros(2))
    assert not env.arrived[0].any()
    xl, yl, _, _ = euler(60, 5850, math.pi / 2, 150)
    xw, yw, _, _ = euler(150, 6450, -math.pi / 2, 150, role=WINGMAN)
    d_gl = math.hypot(xl - goal[0], yl - goal[1])
    d_gw = math.hypot(xw - goal[0], yw - goal[1])
    assert D1 < d_gl < D2 and D1 < d_gw < D2
    # Eq. (6) with S = 0.5 S1, C = 0.5 C1 since d_G < D2.
    S, C = 0.5 * S1, 0.5 * C1
    assert term(res, 0, "edge") == pytest.approx(C * max(0.0, (S - xl) / S), rel=REL)
    assert term(res, 0, "edge") == pytest.approx(-10.0, rel=1e-9)  # not -35 (the un-halved value)
    assert term(res, 1, "edge") == 0.0  # 150 m > S = 100 m


def test_edge_corner_two_boundaries_add():
    env = make_env()
    env.reset(scenario=scenario(uav(120, 7700, math.pi / 2), [uav(9800, 50, 0.0, 100.0)], goal=(5000, 4000)))
    res = env.step(zeros(2))
    xl, yl, _, _ = euler(120, 7700, math.pi / 2, 150)
    xw, yw, _, _ = euler(9800, 50, 0.0, 100, role=WINGMAN)
    # Eq. (6): left (120 m) and top (150 m) edges both below S1.
    exp_leader = C1 * ((S1 - xl) / S1 + (S1 - (H - yl)) / S1)
    # right (100 m) and bottom (50 m).
    exp_wing = C1 * ((S1 - (W - xw)) / S1 + (S1 - yw) / S1)
    assert exp_leader == pytest.approx(-32.5, rel=1e-9)
    assert exp_wing == pytest.approx(-62.5, rel=1e-9)
    assert term(res, 0, "edge") == pytest.approx(exp_leader, rel=REL)
    assert term(res, 1, "edge") == pytest.approx(exp_wing, rel=REL)


# ----------------------------------------------------------------------------- obs (Eq. 7)


@pytest.mark.parametrize("d", [200.0, 250.0, 350.0, 599.0, 600.0, 650.0, 1500.0])
def test_obstacle_ramp(d):
    """Leader ends at (5000, 4000), the obstacle centre d metres above it."""
    env = make_env()
    env.reset(scenario=scenario(uav(4850, 4000), [uav(3000, 2000)], obstacles=[(5000.0, 4000.0 + d, R_O)]))
    res = env.step(zeros(2))
    assert env.alive[0].all()
    # Eq. (7): (d_O - 3 R_O) / (20 R_O) for R_O <= d_O <= 3 R_O, else 0; the paper writes it
    # in pixels as (d_O - 60) / 400.
    expected = (d - 3.0 * R_O) / (20.0 * R_O) if R_O <= d <= 3.0 * R_O else 0.0
    if R_O <= d <= 3.0 * R_O:
        assert expected == pytest.approx((d / 10.0 - 60.0) / 400.0, rel=1e-12)
    assert term(res, 0, "obs") == pytest.approx(expected, rel=REL, abs=1e-15)
    assert term(res, 1, "obs") == 0.0  # the wingman is far away


def test_obstacle_rim_is_minus_one_tenth():
    env = make_env()
    env.reset(scenario=scenario(uav(4850, 4000), [uav(3000, 2000)], obstacles=[(5000.0, 4200.0, R_O)]))
    res = env.step(zeros(2))
    assert term(res, 0, "obs") == pytest.approx(-0.1, rel=REL)


def test_obstacle_ramp_scales_with_radius_for_wingman():
    r = 300.0
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 6000), [uav(4850, 4000)], obstacles=[(5000.0, 4500.0, r)]))
    res = env.step(zeros(2))
    xw, yw, _, _ = euler(4850, 4000, 0.0, 150, role=WINGMAN)
    d = math.hypot(xw - 5000.0, yw - 4500.0)
    assert term(res, 1, "obs") == pytest.approx((d - 3.0 * r) / (20.0 * r), rel=REL)


@pytest.mark.parametrize("who", [0, 1])
def test_obstacle_collision_is_P1(who):
    leader, wing = uav(5000, 4000), uav(5000, 2000)
    ob = (5300.0, 4000.0 if who == 0 else 2000.0, R_O)  # ends 150 m from the centre
    env = make_env()
    env.reset(scenario=scenario(leader, [wing], obstacles=[ob]))
    res = env.step(zeros(2))
    assert term(res, who, "obs") == P1_ROLE[who]
    assert term(res, who, "time_penalty") == 0.0  # Eq. (11): no C5 once crashed
    assert not env.alive[0, who]


# ----------------------------------------------------------------------------- goal (Eq. 8)


def test_goal_heading_deviation():
    goal = (8000.0, 4000.0)
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 3000, 0.2), [uav(2800, 5000, -0.7, 200.0)], goal=goal))
    res = env.step(np.array([[[0.0, 0.5], [0.3, -0.4]]]))
    xl, yl, pl, _ = euler(3000, 3000, 0.2, 150, (0.0, 0.5))
    xw, yw, pw, _ = euler(2800, 5000, -0.7, 200, (0.3, -0.4), WINGMAN)
    # Eq. (8): r_goal = -C2 |phi|, phi = psi - theta (rad) while d_G > D1.
    assert term(res, 0, "goal") == pytest.approx(-C2["leader"] * abs(heading_error(xl, yl, pl, goal)), rel=REL)
    assert term(res, 1, "goal") == pytest.approx(-C2["wingman"] * abs(heading_error(xw, yw, pw, goal)), rel=REL)


def test_goal_heading_deviation_is_wrapped():
    # Wingman flying at psi = 3.0 with the goal at a bearing just below -pi + 0.14: psi - theta
    # is about 6.0 rad unwrapped, about -0.28 rad wrapped.
    goal = (1000.0, 3950.0)
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 6000, math.pi), [uav(5000, 4500, 3.0, 100.0)], goal=goal))
    res = env.step(zeros(2))
    xw, yw, pw, _ = euler(5000, 4500, 3.0, 100, role=WINGMAN)
    raw = pw - math.atan2(goal[1] - yw, goal[0] - xw)
    assert raw > math.pi  # the wrap matters here
    phi = raw - 2.0 * math.pi
    assert abs(phi) < 0.5
    assert term(res, 1, "goal") == pytest.approx(-C2["wingman"] * abs(phi), rel=REL)


def test_goal_reward_paid_once_on_arrival():
    goal = (6000.0, 4000.0)
    env = make_env()
    # Leader: 5320 -> 5470 (530 m) -> 5620 (380 m): arrives at step 2. Wingman far off.
    env.reset(scenario=scenario(uav(5320, 4000), [uav(3000, 2000, 0.0, 100.0)], goal=goal))
    r1 = env.step(zeros(2))
    r2 = env.step(zeros(2))
    r3 = env.step(zeros(2))
    x1, y1, p1, _ = euler(5320, 4000, 0.0, 150)
    assert term(r1, 0, "goal") == pytest.approx(-C2["leader"] * abs(heading_error(x1, y1, p1, goal)), abs=1e-12)
    assert term(r2, 0, "goal") == P["leader"]
    assert term(r3, 0, "goal") == 0.0  # holding at the goal: no per-step terms
    assert np.all(r3.terms[0, 0] == 0.0)


def test_goal_reward_wingman_arrival():
    goal = (6000.0, 4000.0)
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 6000), [uav(5470, 4000, 0.0, 150.0)], goal=goal))
    res = env.step(zeros(2))
    assert env.arrived[0].tolist() == [False, True]
    assert term(res, 1, "goal") == P["wingman"]


# ----------------------------------------------------------------------------- follow (Eq. 9)


WINGMAN_STARTS = [(5250.0, 4100.0), (4800.0, 4200.0), (5100.0, 3700.0), (4900.0, 3900.0)]


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_follow_gaussian_formation_reward(k):
    env = make_env(wingmen=k)
    starts = WINGMAN_STARTS[:k]
    env.reset(scenario=scenario(uav(5000, 4000), [uav(x, y) for x, y in starts]))
    res = env.step(zeros(k + 1))
    xl, yl, _, _ = euler(5000, 4000, 0.0, 150)
    q = slots((xl, yl), k)
    g = []
    for (x0, y0), (qx, qy) in zip(starts, q):
        x, y, _, _ = euler(x0, y0, 0.0, 150, role=WINGMAN)
        g.append(gauss(math.hypot(x - qx, y - qy)))
    # Eq. (9): leader C3 * sum_i exp(-d_i^2 / 2 sigma^2); wingman k: its own term (i = k).
    assert term(res, 0, "follow") == pytest.approx(C3["leader"] * sum(g), rel=REL)
    for i in range(k):
        assert term(res, i + 1, "follow") == pytest.approx(C3["wingman"] * g[i], rel=REL)
    assert max(g) > 0.1  # the test exercises a non-trivial Gaussian


def test_follow_slot_geometry_two_wingmen_by_hand():
    # N = 3: a_1 = 0, a_2 = 2 pi / 3. Wingman 1 exactly at its slot, wingman 2 150 m (= sigma) off.
    env = make_env(wingmen=2)
    lx, ly = 5150.0, 4000.0  # leader after the step
    q2 = (lx + 300.0 * math.cos(2.0 * math.pi / 3.0), ly + 300.0 * math.sin(2.0 * math.pi / 3.0))
    env.reset(scenario=scenario(uav(5000, 4000), [uav(lx + 300.0 - 150.0, ly), uav(q2[0] - 150.0 - 150.0, q2[1])]))
    res = env.step(zeros(3))
    g2 = math.exp(-0.5)  # d = sigma
    assert term(res, 1, "follow") == pytest.approx(400.0, rel=REL)
    assert term(res, 2, "follow") == pytest.approx(400.0 * g2, rel=REL)
    assert term(res, 0, "follow") == pytest.approx(300.0 * (1.0 + g2), rel=REL)


@pytest.mark.parametrize("d, flag", [(350.0, 1), (399.0, 1), (410.0, 0)])
def test_follow_zero_when_leader_obstacle_flag(d, flag):
    """of = 1 when the leader's nearest obstacle centre is closer than 2 R_O."""
    env = make_env()
    # Leader ends at (5150, 4000); the obstacle sits d metres below; the wingman ends at its slot.
    env.reset(scenario=scenario(uav(5000, 4000), [uav(5300, 4000)], obstacles=[(5150.0, 4000.0 - d, R_O)]))
    res = env.step(zeros(2))
    assert res.next_obs[0, 0, 8] == flag
    if flag:
        assert term(res, 0, "follow") == 0.0 and term(res, 1, "follow") == 0.0
    else:
        assert term(res, 0, "follow") == pytest.approx(C3["leader"], rel=REL)
        assert term(res, 1, "follow") == pytest.approx(C3["wingman"], rel=REL)


def test_follow_zero_once_leader_arrived():
    goal = (6000.0, 4000.0)
    env = make_env()
    # Leader arrives at step 2; the wingman trails exactly in its slot (300 m ahead, same speed).
    env.reset(scenario=scenario(uav(5320, 4000), [uav(5620, 3000)], goal=goal))
    r1 = env.step(zeros(2))
    assert term(r1, 0, "follow") > 0.0
    r2 = env.step(zeros(2))
    assert env.arrived[0, 0]
    assert term(r2, 0, "follow") == 0.0 and term(r2, 1, "follow") == 0.0
    r3 = env.step(zeros(2))
    assert term(r3, 1, "follow") == 0.0  # win = 1 while the leader holds


def test_follow_zero_for_wingman_destroyed_this_step():
    env = make_env()
    # Wingman ends 150 m from an obstacle centre: hit. The leader is far from that obstacle.
    env.reset(scenario=scenario(uav(5000, 4000), [uav(5300, 4000)], obstacles=[(5600.0, 4000.0, R_O)]))
    res = env.step(zeros(2))
    assert not env.alive[0, 1]
    assert term(res, 1, "follow") == 0.0
    assert term(res, 0, "follow") == 0.0


def test_follow_zero_on_leader_collision_step():
    """Eq. (9): r_follow only 'provided that the leader UAV has not crashed'."""
    env = make_env(dt=5.0)
    # Leader jumps 1000 m across an obstacle (swept hit) and ends 500 m (> 2 R_O) from its centre;
    # the wingman flies parallel, clear of it, near its slot.
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 200.0), [uav(5300, 3700, 0.0, 200.0)], obstacles=[(5500.0, 4000.0, R_O)]))
    res = env.step(zeros(2))
    assert res.done[0] and not env.alive[0, 0]
    assert term(res, 0, "follow") == 0.0
    assert term(res, 1, "follow") == 0.0


# ----------------------------------------------------------------------------- stagnation (Eq. 10)


def test_stagnation_never_triggers_with_default_threshold():
    """N_max = 50 m per 1 s: slower than any UAV's minimum speed (100 m/s)."""
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 100.0), [uav(4700, 4000, 0.0, 100.0)]))
    for _ in range(3):
        res = env.step(np.array([[[-1.0, 0.0], [-1.0, 0.0]]]))
        assert term(res, 0, "stagnation") == 0.0 and term(res, 1, "stagnation") == 0.0
    assert env.stagnation[0].tolist() == [0.0, 0.0]


def test_stagnation_counter_increments_each_stagnating_step():
    cfg = load_config(None, ["reward.stagnation_distance=1000"])
    env = make_env(reward_cfg=cfg.reward)
    env.reset(scenario=scenario(uav(3000, 4000, 0.0, 150.0), [uav(2700, 4000, 0.0, 150.0)]))
    for n_s in (1, 2, 3, 4):
        res = env.step(zeros(2))
        # Eq. (10): Delta = 150 m < N_max = 1000 m: N_S += 1 and r = -C4 N_S.
        assert env.stagnation[0].tolist() == [float(n_s), float(n_s)]
        assert term(res, 0, "stagnation") == pytest.approx(-C4["leader"] * n_s, rel=REL)
        assert term(res, 1, "stagnation") == pytest.approx(-C4["wingman"] * n_s, rel=REL)


def test_stagnation_counter_decrements_and_pays_nothing_when_moving():
    cfg = load_config(None, ["reward.stagnation_distance=160"])
    env = make_env(reward_cfg=cfg.reward)
    # Leader accelerates 3 m/s^2 from 155 m/s: displacements 155, 158, 161, 164, 167 m vs 160 m.
    env.reset(scenario=scenario(uav(3000, 4000, 0.0, 155.0), [uav(2700, 4000, 0.0, 300.0)]))
    expected_ns = [1, 2, 1, 0, 0]
    expected_r = [-0.1, -0.2, 0.0, 0.0, 0.0]
    for n_s, r in zip(expected_ns, expected_r):
        res = env.step(np.array([[[1.0, 0.0], [0.0, 0.0]]]))
        assert env.stagnation[0, 0] == n_s
        assert term(res, 0, "stagnation") == pytest.approx(r, rel=REL, abs=1e-15)
        assert term(res, 1, "stagnation") == 0.0  # 300 m per step: never stagnating
        assert env.stagnation[0, 1] == 0.0


def test_stagnation_threshold_scales_with_dt():
    """N_max is per 1 s of flight: at dt = 0.1 a 150 m/s UAV moves 15 m < 1000 m x 0.1."""
    cfg = load_config(None, ["reward.stagnation_distance=1000"])
    env = make_env(reward_cfg=cfg.reward, dt=0.1)
    env.reset(scenario=scenario(uav(3000, 4000, 0.0, 150.0), [uav(2700, 4000, 0.0, 150.0)]))
    res = env.step(zeros(2))
    assert term(res, 0, "stagnation") == pytest.approx(-0.1, rel=REL)
    cfg = load_config(None, ["reward.stagnation_distance=140"])
    env = make_env(reward_cfg=cfg.reward, dt=0.1)  # threshold 14 m < 15 m
    env.reset(scenario=scenario(uav(3000, 4000, 0.0, 150.0), [uav(2700, 4000, 0.0, 150.0)]))
    res = env.step(zeros(2))
    assert term(res, 0, "stagnation") == 0.0


# ----------------------------------------------------------------------------- time penalty (Eq. 11)


def test_time_penalty_while_flying_only():
    goal = (6000.0, 4000.0)
    env = make_env(wingmen=2)
    # Leader arrives at step 2; wingman 1 hits an obstacle at step 1; wingman 2 keeps flying.
    env.reset(
        scenario=scenario(
            uav(5320, 4000), [uav(3000, 2000), uav(3000, 6000, 0.0, 100.0)], goal=goal, obstacles=[(3300.0, 2000.0, R_O)]
        )
    )
    r1 = env.step(zeros(3))
    assert [term(r1, i, "time_penalty") for i in range(3)] == [C5["leader"], 0.0, C5["wingman"]]
    r2 = env.step(zeros(3))
    assert [term(r2, i, "time_penalty") for i in range(3)] == [0.0, 0.0, C5["wingman"]]  # leader arrives
    r3 = env.step(zeros(3))
    assert [term(r3, i, "time_penalty") for i in range(3)] == [0.0, 0.0, C5["wingman"]]  # leader holds


# ----------------------------------------------------------------------------- speed (Eq. 12)


def test_speed_coordination_uses_velocity_vectors():
    env = make_env(wingmen=4)
    lead = (5000.0, 4000.0, 0.0, 150.0)
    wings = [
        (4850.0, 4200.0, 0.0, 160.0),  # |dv| = 10 m/s, 244 m away: counts
        (4850.0, 3800.0, 0.2, 150.0),  # same speed, 0.2 rad apart: |dv| = 29.9 m/s: does not count
        (5000.0, 5000.0, 0.0, 150.0),  # same velocity but 1000 m away: does not count
        (4850.0, 4100.0, 0.0, 169.0),  # 19 m/s apart before the step, 27 m/s after accelerating: does not count
    ]
    env.reset(scenario=scenario(uav(*lead), [uav(*w) for w in wings]))
    actions = np.array([[[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]])  # last: v(t+1) = 169 + 8 = 177
    res = env.step(actions)
    xl, yl, pl, vl = euler(*lead)
    vel_l = (vl * math.cos(pl), vl * math.sin(pl))
    expected = []
    for w, a in zip(wings, actions[0, 1:]):
        x, y, p, v = euler(*w, action=tuple(a), role=WINGMAN)
        l_i = math.hypot(x - xl, y - yl)
        dv = math.hypot(v * math.cos(p) - vel_l[0], v * math.sin(p) - vel_l[1])  # Eq. (12): ||v_i - v_0||_2
        expected.append(1.0 if 0.0 <= l_i <= D3 and dv < C6 else 0.0)
    assert expected == [1.0, 0.0, 0.0, 0.0]
    assert term(res, 0, "speed") == pytest.approx(sum(expected), rel=REL)
    for i, h in enumerate(expected):
        assert term(res, i + 1, "speed") == h


def test_speed_coordination_counts_every_matching_wingman():
    env = make_env(wingmen=3)
    env.reset(scenario=scenario(uav(5000, 4000), [uav(5100, 4100, 0.0, 155.0), uav(4900, 3900, 0.05, 150.0), uav(5000, 4300, 0.0, 140.0)]))
    res = env.step(zeros(4))
    # dv: 5 m/s; 150 * 2 sin(0.025) = 7.5 m/s; 10 m/s; all within 500 m -> 3.
    assert term(res, 0, "speed") == 3.0
    assert [term(res, i, "speed") for i in (1, 2, 3)] == [1.0, 1.0, 1.0]
