"""Reward terms of Section 3.3 at arrival: Eq. (13) and termination, dtgo (Eq. 16), the weighted
sum (Eq. 15), the PettingZoo adapter's rewards and the masac baseline, at hand-built states.

Every expected value is computed here from the paper's equations, never by calling
`swarmctl.env.rewards` (constants and builders: tests/paper_rewards.py).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarmctl.config import TERMS, Config, TermWeights, load_config, unit_weights
from swarmctl.env import parallel_env
from tests.paper_rewards import (C1, C2, C3, C5, C6, C7, D, D3, P, P1_ROLE, P2, P3, R_O, REL, S1, T, T_MAX, TGO_CAP,
                                 TGO_FLOOR, LEADER, UNIT, WINGMAN, euler, gauss, heading_error, make_env, scenario,
                                 slots, term, uav, zeros)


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
    env = make_env()
    env.reset(scenario=scenario(uav(2000, 4000, 0.0, 150.0), [uav(7450, 4000, 0.0, 200.0)], goal=(8000.0, 4000.0), obstacles=()))
    first = env.step(np.zeros((1, 2, 2)))
    assert env.arrived[0, 1] and not env.arrived[0, 0]
    second = env.step(np.zeros((1, 2, 2)))
    idx = TERMS.index("dtgo")
    tgo_leader = (8000.0 - 2300.0) / 150.0  # after step 2 the leader is at x = 2300, heading at the goal
    assert second.terms[0, 1, idx] == pytest.approx(-100.0 * min(tgo_leader, 10.0))
    assert second.terms[0, 1, TERMS.index("goal")] == 0.0  # other per-step terms stop while holding
    assert first.terms[0, 1, TERMS.index("goal")] == 1000.0


def test_leaving_the_plane_costs_p1_in_edge():
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 150.0), [uav(9950, 4000, 0.0, 200.0)], goal=(5000.0, 7000.0), obstacles=()))
    res = env.step(np.zeros((1, 2, 2)))
    assert not env.alive[0, 1] and res.terminated[0, 1]
    assert res.terms[0, 1, TERMS.index("edge")] == P1_ROLE[1]
    assert res.terms[0, 0, TERMS.index("edge")] == 0.0
