"""Reward terms of Section 3.3 at hand-built states, each checked against the paper's formula.

Every expected value is computed here from the paper's equations (Hu et al., Symmetry 2025,
Section 3.3, Table 2 in metres: 1 px = 10 m), never by calling `swarmctl.env.rewards`.
Positions after a step come from Eq. (2) (explicit Euler) written out in `euler` below.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarmctl.config import TERMS, Config, EnvConfig, RewardConfig, TermWeights, load_config, unit_weights
from swarmctl.env import SwarmEnv, parallel_env
from tests.helpers import hand_wrap

REL = 1e-9
T = {name: i for i, name in enumerate(TERMS)}

# Table 2 (lengths x 10 m) and Section 5.1.
W, H = 10_000.0, 8_000.0
R_O = 200.0  # obstacle radius
D1 = 400.0  # arrival threshold
D2 = 500.0  # proximity threshold
S1 = 200.0  # basic safety boundary threshold
C1 = -50.0  # basic boundary penalty coefficient
P1 = -500.0  # collision penalty (Table 2)
P1_ROLE = {0: P1, 1: -1500.0}  # the wingman's is -1500 by default (deviation 35, docs/model.md)
C2 = {"leader": 10.0, "wingman": 5.0}
C3 = {"leader": 300.0, "wingman": 400.0}
C4 = {"leader": 0.1, "wingman": 1.0}
C5 = {"leader": -0.6, "wingman": -0.5}
C6 = 20.0  # m/s
C7 = 100.0
D = 300.0
SIGMA = 150.0
D3 = 500.0
P = {"leader": 2000.0, "wingman": 1000.0}
P2, P3 = 1500.0, 1000.0
T_MAX = 10  # steps
TGO_CAP = 10.0  # s (the library's bound on |dt_go|; the paper leaves it unbounded)
TGO_FLOOR = 100.0  # m/s (the library's floor on the closing speed V_C; the paper has none)
LEADER = dict(v_min=100.0, v_max=200.0, a_max=3.0, w_max=0.6)
WINGMAN = dict(v_min=100.0, v_max=500.0, a_max=8.0, w_max=1.2)
FAR_OBSTACLE = ((1000.0, 1000.0, 200.0),)


# ----------------------------------------------------------------------------- helpers


def uav(x, y, heading=0.0, speed=150.0):
    return {"x": float(x), "y": float(y), "heading": float(heading), "speed": float(speed)}


def scenario(leader, wingmen, goal=(9000.0, 4000.0), obstacles=FAR_OBSTACLE):
    return {
        "leader": leader,
        "wingmen": list(wingmen),
        "goal": {"x": float(goal[0]), "y": float(goal[1])},
        "obstacles": [{"x": float(x), "y": float(y), "radius": float(r)} for x, y, r in obstacles],
    }


UNIT = unit_weights(RewardConfig())  # the reward as written: every weight 1


def make_env(wingmen=1, reward_cfg: RewardConfig | None = None, **env_overrides) -> SwarmEnv:
    """env_overrides are EnvConfig fields (dt, reward="masac", ...); reward_cfg the RewardConfig
    (default: the paper's coefficients with unit weights)."""
    cfg = replace(EnvConfig(), wingmen=wingmen, **env_overrides)
    return SwarmEnv(cfg, reward_cfg if reward_cfg is not None else UNIT, n_envs=1, auto_reset=False)


def zeros(n_uavs):
    return np.zeros((1, n_uavs, 2))




def euler(x, y, psi, v, action=(0.0, 0.0), role=LEADER, dt=1.0):
    """Eq. (2): the state after one explicit-Euler step."""
    a = min(max(action[0], -1.0), 1.0) * role["a_max"]
    w = min(max(action[1], -1.0), 1.0) * role["w_max"]
    return (
        x + v * math.cos(psi) * dt,
        y + v * math.sin(psi) * dt,
        hand_wrap(psi + w * dt),
        min(max(v + a * dt, role["v_min"]), role["v_max"]),
    )


def heading_error(x, y, psi, goal):
    """phi = psi - theta, theta the bearing to the goal (Eq. 8, Figure 3a), wrapped to (-pi, pi]."""
    return hand_wrap(psi - math.atan2(goal[1] - y, goal[0] - x))


def gauss(d):
    """exp(-d^2 / (2 sigma^2)) of Eq. (9)."""
    return math.exp(-(d * d) / (2.0 * SIGMA * SIGMA))


def term(res, i, name):
    return float(res.terms[0, i, T[name]])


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


def slots(leader_xy, n_wingmen):
    """Q_i = L + D (cos a_i, sin a_i), a_i = (i - 1) 2 pi / N, N = n_wingmen + 1 UAVs."""
    n = n_wingmen + 1
    return [
        (leader_xy[0] + D * math.cos((i - 1) * 2.0 * math.pi / n), leader_xy[1] + D * math.sin((i - 1) * 2.0 * math.pi / n))
        for i in range(1, n_wingmen + 1)
    ]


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


# ----------------------------------------------------------------------------- reachstep (Eq. 13), termination


def _arrival_scenario(wingmen_starts, goal=(6000.0, 4000.0)):
    return scenario(uav(5320, 4000), [uav(x, y) for x, y in wingmen_starts], goal=goal)


def test_reachstep_and_termination_success():
    """Leader arrives at step 2, wingman 1 at step 2, wingman 2 at step 4."""
    env = make_env(wingmen=2)
    # 5320 -> 5620 after 2 steps (383 m with a 50 m offset), 5020 -> 5620 after 4 steps.
    env.reset(scenario=_arrival_scenario([(5320.0, 3950.0), (5020.0, 4050.0)]))
    got = [env.step(zeros(3)) for _ in range(4)]
    assert env.arrive_step[0].tolist() == [2, 2, 4]
    # Eq. (13): r_reachstep[i] = 200 - 20 |t_f,i - t_lead| when |dt_i| < T_max, paid as the pair completes.
    r = lambda gap: 200.0 - 20.0 * gap if gap < T_MAX else 0.0  # noqa: E731
    expected = {
        1: [0.0, 0.0, 0.0],
        2: [r(0), r(0), 0.0],
        3: [0.0, 0.0, 0.0],
        4: [r(2), 0.0, r(2)],
    }
    for step, res in enumerate(got, start=1):
        np.testing.assert_allclose(res.terms[0, :, T["reachstep"]], expected[step], rtol=REL)
    # r_termination case 1: P2 - t on the final step, t = 4 elapsed steps.
    assert got[3].done[0] and bool(got[3].episodes.success[0])
    for step, res in enumerate(got, start=1):
        assert term(res, 0, "termination") == pytest.approx(P2 - 4 if step == 4 else 0.0, rel=REL)
        assert term(res, 1, "termination") == 0.0 and term(res, 2, "termination") == 0.0


def test_reachstep_wingman_first_paid_when_leader_arrives():
    env = make_env()
    # Wingman arrives at step 1 and holds; leader arrives at step 4 (5020 -> 5620).
    env.reset(scenario=scenario(uav(5020, 4000), [uav(5470, 4050)], goal=(6000.0, 4000.0)))
    got = [env.step(zeros(2)) for _ in range(4)]
    assert env.arrive_step[0].tolist() == [4, 1]
    for res in got[:3]:
        assert term(res, 0, "reachstep") == 0.0 and term(res, 1, "reachstep") == 0.0
    assert term(got[3], 0, "reachstep") == pytest.approx(200.0 - 20.0 * 3, rel=REL)
    assert term(got[3], 1, "reachstep") == pytest.approx(200.0 - 20.0 * 3, rel=REL)  # paid while holding
    assert term(got[3], 0, "termination") == pytest.approx(P2 - 4, rel=REL)


def test_termination_leader_only():
    """Case 2: the leader arrives at step 2, the wingman never does; the window closes at step 12."""
    env = make_env()
    env.reset(scenario=scenario(uav(5320, 4000), [uav(5000, 2000, math.pi, 100.0)], goal=(6000.0, 4000.0)))
    for t in range(1, 13):
        res = env.step(zeros(2))
        assert term(res, 0, "reachstep") == 0.0 and term(res, 1, "reachstep") == 0.0
        if t < 12:
            assert not res.done[0]
            assert term(res, 0, "termination") == 0.0
    assert res.done[0] and not res.episodes.success[0]
    assert term(res, 0, "termination") == pytest.approx(P3 - 12, rel=REL)
    assert term(res, 1, "termination") == 0.0


def test_termination_zero_on_leader_collision():
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000), [uav(5000, 2000)], obstacles=[(5300.0, 4000.0, R_O)]))
    res = env.step(zeros(2))
    assert res.done[0]
    assert term(res, 0, "termination") == 0.0


# ----------------------------------------------------------------------------- dtgo (Eq. 16)


def tgo(x, y, psi, v, goal):
    """Eq. (16): t_go = |P - G| / V_C, V_C = v cos(phi), floored at TGO_FLOOR by the library."""
    return math.hypot(x - goal[0], y - goal[1]) / max(v * math.cos(heading_error(x, y, psi, goal)), TGO_FLOOR)


def test_dtgo_remaining_time_difference():
    goal = (6000.0, 4200.0)
    lead, wing = (3000.0, 4000.0, 0.1, 150.0), (2900.0, 3700.0, 0.3, 170.0)
    env = make_env()
    env.reset(scenario=scenario(uav(*lead), [uav(*wing)], goal=goal))
    res = env.step(np.array([[[0.4, -0.1], [0.2, -0.3]]]))
    l = euler(*lead, action=(0.4, -0.1))
    w = euler(*wing, action=(0.2, -0.3), role=WINGMAN)
    diff = abs(tgo(*w, goal) - tgo(*l, goal))
    assert diff < TGO_CAP  # uncapped regime
    # r_dtgo = -C7 |t_go,k - t_go,0|.
    assert term(res, 1, "dtgo") == pytest.approx(-C7 * diff, rel=REL)
    assert term(res, 0, "dtgo") == 0.0  # leader has no dtgo term


def test_dtgo_is_capped_at_ten_seconds():
    goal = (6000.0, 4000.0)
    env = make_env()
    # Wingman 2000 m further from the goal at the same speed: |dt_go| ~ 13 s > 10 s.
    env.reset(scenario=scenario(uav(3000, 4000), [uav(1000, 4000)], goal=goal))
    res = env.step(zeros(2))
    assert tgo(*euler(1000, 4000, 0, 150, role=WINGMAN), goal) - tgo(*euler(3000, 4000, 0, 150), goal) > TGO_CAP
    assert term(res, 1, "dtgo") == pytest.approx(-C7 * TGO_CAP, rel=REL)


def test_dtgo_closing_speed_floor_when_flying_away():
    goal = (6000.0, 4000.0)
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 4000), [uav(3000, 3000, math.pi, 150.0)], goal=goal))
    res = env.step(zeros(2))
    # cos(phi) < 0: V_C floored -> t_go = distance / 100 m/s = 33 s, beyond the cap.
    assert term(res, 1, "dtgo") == pytest.approx(-C7 * TGO_CAP, rel=REL)


def test_dtgo_floor_times_a_uav_that_turns_away_as_one_flying_in_at_the_slowest_speed():
    # A wingman 1.5 km short of the goal flying away from it (a waiting loop): t_go = d / 100 m/s,
    # 16.5 s after the step, against the leader's 19 s: a gap of 2.5 s, not "never arrives".
    goal = (6000.0, 4000.0)
    env = make_env()
    env.reset(scenario=scenario(uav(3000, 4000), [uav(4500, 4000, math.pi, 150.0)], goal=goal))
    res = env.step(zeros(2))
    lead, wing = euler(3000, 4000, 0, 150), euler(4500, 4000, math.pi, 150, role=WINGMAN)
    assert math.cos(heading_error(*wing[:3], goal)) < 0  # flying away
    wing_tgo = math.hypot(wing[0] - goal[0], wing[1] - goal[1]) / TGO_FLOOR
    assert wing_tgo == pytest.approx(16.5, abs=0.2) and tgo(*lead, goal) == pytest.approx(19.0, abs=0.2)
    assert term(res, 1, "dtgo") == pytest.approx(-C7 * abs(wing_tgo - tgo(*lead, goal)), rel=REL)


def test_dtgo_uses_zero_leader_tgo_after_leader_arrival():
    goal = (6000.0, 4000.0)
    env = make_env()
    # Leader arrives at step 2; wingman (5020, 3950) still flying at step 3 (x = 5470).
    env.reset(scenario=scenario(uav(5320, 4000), [uav(5020, 3950)], goal=goal))
    env.step(zeros(2))
    env.step(zeros(2))
    res = env.step(zeros(2))
    assert env.arrived[0].tolist() == [True, False]
    w = (5020.0 + 3 * 150.0, 3950.0, 0.0, 150.0)
    assert w[:2] == pytest.approx(tuple(env.pos[0, 1]), rel=REL)
    expected = -C7 * min(abs(tgo(*w, goal) - 0.0), TGO_CAP)  # t_go,0 = 0 once the leader arrived
    assert -1000.0 < expected < -300.0
    assert term(res, 1, "dtgo") == pytest.approx(expected, rel=REL)


# ----------------------------------------------------------------------------- weighted sum (Eq. 15)


def _busy_scenario():
    # Near the left edge, near an obstacle, wingman near its slot: many non-zero terms.
    return scenario(uav(150, 3850, math.pi / 2), [uav(400, 4100, 1.4, 160.0)], goal=(5000.0, 4000.0), obstacles=[(600.0, 3700.0, R_O)])


def test_reward_is_weighted_sum_of_terms():
    leader_w = {"edge": 2.0, "obs": 3.0, "goal": 2.5, "follow": 0.7, "stagnation": 1.5, "time_penalty": 4.0, "speed": 0.3, "reachstep": 0.2, "termination": 0.1, "dtgo": 9.0}
    wing_w = {"edge": 0.5, "obs": 1.25, "goal": 0.75, "follow": 2.0, "stagnation": 3.0, "time_penalty": 0.1, "speed": 5.0, "reachstep": 0.9, "termination": 7.0, "dtgo": 0.01}
    overrides = [f"reward.leader.weights.{k}={v}" for k, v in leader_w.items()]
    overrides += [f"reward.wingman.weights.{k}={v}" for k, v in wing_w.items()]
    overrides += ["reward.stagnation_distance=1000"]  # make the stagnation term non-zero too
    cfg = load_config(None, overrides)
    env = make_env(reward_cfg=cfg.reward)
    env.reset(scenario=_busy_scenario())
    res = env.step(np.array([[[0.3, 0.2], [-0.5, 0.1]]]))
    lw = np.array([leader_w[n] for n in TERMS])
    ww = np.array([wing_w[n] for n in TERMS])
    assert np.count_nonzero(res.terms[0, 0]) >= 4 and np.count_nonzero(res.terms[0, 1]) >= 4
    assert res.reward[0, 0] == pytest.approx(float(res.terms[0, 0] @ lw), rel=REL)
    assert res.reward[0, 1] == pytest.approx(float(res.terms[0, 1] @ ww), rel=REL)
    # The terms themselves do not depend on the weights.
    base = make_env(reward_cfg=unit_weights(load_config(None, ["reward.stagnation_distance=1000"]).reward))
    base.reset(scenario=_busy_scenario())
    ref = base.step(np.array([[[0.3, 0.2], [-0.5, 0.1]]]))
    np.testing.assert_allclose(res.terms, ref.terms, rtol=REL)
    np.testing.assert_allclose(ref.reward, ref.terms.sum(axis=-1), rtol=REL)


def test_reward_weight_single_override_and_replace():
    cfg = load_config("configs/unit-weights.toml", ["reward.leader.weights.goal=2.5"])
    env = make_env(reward_cfg=cfg.reward)
    env.reset(scenario=_busy_scenario())
    res = env.step(zeros(2))
    t = res.terms[0]
    assert res.reward[0, 0] == pytest.approx(t[0].sum() + 1.5 * t[0, T["goal"]], rel=REL)
    assert res.reward[0, 1] == pytest.approx(t[1].sum(), rel=REL)
    # Same via dataclasses.replace.
    rc = UNIT
    rc = replace(rc, wingman=replace(rc.wingman, weights=TermWeights(follow=-2.0, dtgo=0.0)))
    env = make_env(reward_cfg=rc)
    env.reset(scenario=_busy_scenario())
    res = env.step(zeros(2))
    t = res.terms[0]
    assert res.reward[0, 0] == pytest.approx(t[0].sum(), rel=REL)
    assert res.reward[0, 1] == pytest.approx(t[1].sum() - 3.0 * t[1, T["follow"]] - t[1, T["dtgo"]], rel=REL)


def test_full_step_terms_by_hand():
    """Every term of one busy step against the paper's formulas."""
    sc = _busy_scenario()
    goal = (5000.0, 4000.0)
    env = make_env()
    env.reset(scenario=sc)
    res = env.step(zeros(2))
    xl, yl, pl, vl = euler(150, 3850, math.pi / 2, 150)
    xw, yw, pw, vw = euler(400, 4100, 1.4, 160, role=WINGMAN)
    d_ol = math.hypot(xl - 600, yl - 3700)
    d_ow = math.hypot(xw - 600, yw - 3700)
    exp_l = np.zeros(len(TERMS))
    exp_w = np.zeros(len(TERMS))
    exp_l[T["edge"]] = C1 * max(0.0, (S1 - xl) / S1)  # Eq. (6)
    exp_w[T["edge"]] = 0.0
    exp_l[T["obs"]] = (d_ol - 3 * R_O) / (20 * R_O) if d_ol <= 3 * R_O else 0.0  # Eq. (7)
    exp_w[T["obs"]] = (d_ow - 3 * R_O) / (20 * R_O) if d_ow <= 3 * R_O else 0.0
    exp_l[T["goal"]] = -C2["leader"] * abs(heading_error(xl, yl, pl, goal))  # Eq. (8)
    exp_w[T["goal"]] = -C2["wingman"] * abs(heading_error(xw, yw, pw, goal))
    of = d_ol < 2 * R_O
    g = gauss(math.hypot(xw - (xl + D), yw - yl))  # Eq. (9), N = 2: a_1 = 0
    exp_l[T["follow"]] = 0.0 if of else C3["leader"] * g
    exp_w[T["follow"]] = 0.0 if of else C3["wingman"] * g
    exp_l[T["time_penalty"]], exp_w[T["time_penalty"]] = C5["leader"], C5["wingman"]  # Eq. (11)
    dv = math.hypot(vw * math.cos(pw) - vl * math.cos(pl), vw * math.sin(pw) - vl * math.sin(pl))
    h = float(math.hypot(xw - xl, yw - yl) <= D3 and dv < C6)  # Eq. (12)
    exp_l[T["speed"]], exp_w[T["speed"]] = h, h
    exp_w[T["dtgo"]] = -C7 * min(abs(tgo(xw, yw, pw, vw, goal) - tgo(xl, yl, pl, vl, goal)), TGO_CAP)  # Eq. (16)
    assert exp_l[T["obs"]] < 0 and exp_w[T["obs"]] < 0 and exp_l[T["edge"]] < 0
    np.testing.assert_allclose(res.terms[0, 0], exp_l, rtol=REL, atol=1e-12)
    np.testing.assert_allclose(res.terms[0, 1], exp_w, rtol=REL, atol=1e-12)
    assert res.reward[0, 0] == pytest.approx(exp_l.sum(), rel=REL)
    assert res.reward[0, 1] == pytest.approx(exp_w.sum(), rel=REL)


# ----------------------------------------------------------------------------- PettingZoo adapter


def test_pettingzoo_reward_terms():
    sc = scenario(uav(5000, 4000, 0.2), [uav(5250, 4100), uav(4800, 4200, -0.3, 180.0)], goal=(8000.0, 5000.0))
    env = parallel_env(wingmen=2, dt=0.1, config=replace(Config(), reward=UNIT))
    obs, infos = env.reset(options={"scenario": sc})
    assert env.agents == ["leader", "wingman_1", "wingman_2"]
    actions = {"leader": np.array([0.5, -0.5]), "wingman_1": np.array([0.0, 1.0]), "wingman_2": np.array([-1.0, 0.0])}
    obs, rewards, terms, truncs, infos = env.step(actions)
    lt, wt = infos["leader"]["reward_terms"], infos["wingman_1"]["reward_terms"]
    assert set(lt) == set(TERMS) - {"dtgo"}
    assert set(wt) == set(TERMS) - {"termination"}
    assert lt["time_penalty"] == C5["leader"] and wt["time_penalty"] == C5["wingman"]
    goal = (8000.0, 5000.0)
    xl, yl, pl, vl = euler(5000, 4000, 0.2, 150, (0.5, -0.5), LEADER, 0.1)
    x1, y1, p1, v1 = euler(5250, 4100, 0.0, 150, (0.0, 1.0), WINGMAN, 0.1)
    x2, y2, p2, v2 = euler(4800, 4200, -0.3, 180, (-1.0, 0.0), WINGMAN, 0.1)
    assert lt["goal"] == pytest.approx(-C2["leader"] * abs(heading_error(xl, yl, pl, goal)), rel=REL)
    assert wt["goal"] == pytest.approx(-C2["wingman"] * abs(heading_error(x1, y1, p1, goal)), rel=REL)
    q = slots((xl, yl), 2)
    g1 = gauss(math.hypot(x1 - q[0][0], y1 - q[0][1]))
    g2 = gauss(math.hypot(x2 - q[1][0], y2 - q[1][1]))
    assert lt["follow"] == pytest.approx(C3["leader"] * (g1 + g2), rel=REL)
    assert wt["follow"] == pytest.approx(C3["wingman"] * g1, rel=REL)
    assert infos["wingman_2"]["reward_terms"]["follow"] == pytest.approx(C3["wingman"] * g2, rel=REL)
    assert rewards["leader"] == pytest.approx(sum(lt.values()), rel=REL)
    assert rewards["wingman_1"] == pytest.approx(sum(wt.values()), rel=REL)
    # Same numbers as the batched core.
    core = make_env(wingmen=2, dt=0.1)
    core.reset(scenario=sc)
    res = core.step(np.array([[actions["leader"], actions["wingman_1"], actions["wingman_2"]]]))
    for i, agent in enumerate(env.possible_agents):
        for name, value in infos[agent]["reward_terms"].items():
            assert value == pytest.approx(res.terms[0, i, T[name]], rel=REL, abs=1e-15)


# ----------------------------------------------------------------------------- masac baseline


def test_masac_baseline_terms():
    """The baseline (Fang et al. 2024): edge/obs as Eq. (6)/(7); goal -k d_G; wingman follow and speed."""
    goal = (9000.0, 4000.0)
    env = make_env(wingmen=2, reward="masac")
    env.reset(
        scenario=scenario(
            uav(150, 4000, math.pi / 2), [uav(400, 4100, 0.0, 140.0), uav(2000, 5000, 0.0, 150.0)], goal=goal, obstacles=[(300.0, 4500.0, R_O)]
        )
    )
    res = env.step(zeros(3))
    k_goal, near_d, near_r, k_far, bonus = 1e-3, 500.0, 1.0, 1e-3, 1.0  # MasacReward defaults
    xl, yl, pl, vl = euler(150, 4000, math.pi / 2, 150)
    w1 = euler(400, 4100, 0.0, 140, role=WINGMAN)
    w2 = euler(2000, 5000, 0.0, 150, role=WINGMAN)
    d_ol = math.hypot(xl - 300, yl - 4500)
    exp = np.zeros((3, len(TERMS)))
    exp[0, T["edge"]] = C1 * (S1 - xl) / S1
    exp[0, T["obs"]] = (d_ol - 3 * R_O) / (20 * R_O)
    for i, (x, y, _, _) in enumerate([(xl, yl, pl, vl), w1, w2]):
        exp[i, T["goal"]] = -k_goal * math.hypot(x - goal[0], y - goal[1])
    for i, (x, y, _, v) in enumerate([w1, w2], start=1):
        l_i = math.hypot(x - xl, y - yl)
        exp[i, T["follow"]] = near_r if l_i <= near_d else -k_far * l_i
        exp[i, T["speed"]] = bonus if (l_i <= near_d and abs(v - vl) < C6) else 0.0
        d_o = math.hypot(x - 300, y - 4500)
        exp[i, T["obs"]] = (d_o - 3 * R_O) / (20 * R_O) if d_o <= 3 * R_O else 0.0
    assert exp[1, T["follow"]] == 1.0 and exp[1, T["speed"]] == 1.0 and exp[2, T["follow"]] < 0.0
    np.testing.assert_allclose(res.terms[0], exp, rtol=REL, atol=1e-12)
    np.testing.assert_allclose(res.reward[0], exp.sum(axis=1), rtol=REL)


def test_dtgo_reaches_a_wingman_holding_early():
    """A wingman that arrives early holds at the goal but keeps paying -C7 |0 - t_go,0|."""
    from tests.helpers import make_env as _make_env

    env = _make_env()
    env.reset(
        scenario={
            "leader": {"x": 2000.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
            "wingmen": [{"x": 7450.0, "y": 4000.0, "heading": 0.0, "speed": 200.0}],
            "goal": {"x": 8000.0, "y": 4000.0},
            "obstacles": [],
        }
    )
    first = env.step(np.zeros((1, 2, 2)))
    assert env.arrived[0, 1] and not env.arrived[0, 0]
    second = env.step(np.zeros((1, 2, 2)))
    idx = TERMS.index("dtgo")
    tgo_leader = (8000.0 - 2300.0) / 150.0  # after step 2 the leader is at x = 2300, heading at the goal
    assert second.terms[0, 1, idx] == pytest.approx(-100.0 * min(tgo_leader, 10.0))
    assert second.terms[0, 1, TERMS.index("goal")] == 0.0  # other per-step terms stop while holding
    assert first.terms[0, 1, TERMS.index("goal")] == 1000.0


def test_leaving_the_plane_costs_p1_in_edge():
    from tests.helpers import make_env as _make_env

    env = _make_env()
    env.reset(
        scenario={
            "leader": {"x": 5000.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
            "wingmen": [{"x": 9950.0, "y": 4000.0, "heading": 0.0, "speed": 200.0}],
            "goal": {"x": 5000.0, "y": 7000.0},
            "obstacles": [],
        }
    )
    res = env.step(np.zeros((1, 2, 2)))
    assert not env.alive[0, 1] and res.terminated[0, 1]
    assert res.terms[0, 1, TERMS.index("edge")] == P1_ROLE[1]
    assert res.terms[0, 0, TERMS.index("edge")] == 0.0
