"""The local planner and the "relative-tgo-plan" observation (docs/model.md deviation 38)."""

from __future__ import annotations

import numpy as np

from swarmctl.env.geometry import wrap_angle
from swarmctl.env.observations import OBS_BOUND, hold_side, obs_fields, wait_angle
from swarmctl.env.planner import PLAN_MARGIN, PLAN_MIN_REACH, PLAN_REACH, planned_heading, time_to_zone
from tests.helpers import make_env, scenario

PLANE = (10_000.0, 8_000.0)


def test_planner_goes_straight_when_free_and_round_a_zone_in_the_way():
    pos = np.array([[[5000.0, 4000.0], [4700.0, 4000.0]]])
    heading, speed, turn = np.zeros((1, 2)), np.full((1, 2), 150.0), np.array([0.6, 1.2])
    target = np.array([[[8000.0, 4000.0], [5000.0, 4000.0]]])
    zones, radius = np.array([[[6500.0, 4000.0]]]), np.array([[200.0]])

    def plan(z, r=radius, h=heading):
        return planned_heading(pos, h, speed, turn, target, z, r, plane=PLANE)

    # the leader's ray (2 km) needs 350 m beside a centre 1.5 km ahead: asin(350 / 1500) = 13.5 deg -> 15 deg
    np.testing.assert_allclose(plan(zones)[0], [np.deg2rad(15.0), 0.0], atol=1e-6)
    # env.plan_margin = 400: 600 m beside it, asin(600 / 1500) = 23.6 deg -> 25 deg
    wide = planned_heading(pos, heading, speed, turn, target, zones, radius, plane=PLANE, margin=400.0)
    np.testing.assert_allclose(wide[0], [np.deg2rad(25.0), 0.0], atol=1e-6)
    # env.plan_turn_cost: a leader heading 6 deg right of the bearing is sent round the zone's
    # left side by default (the +15 deg candidate is tried first) and round its right with a cost
    right = np.array([[-0.1, 0.0]])
    np.testing.assert_allclose(plan(zones, h=right)[0, 0], np.deg2rad(15.0), atol=1e-6)
    costly = planned_heading(pos, right, speed, turn, target, zones, radius, plane=PLANE, turn_cost=1.0)
    np.testing.assert_allclose(costly[0], [np.deg2rad(-15.0), 0.0], atol=1e-6)
    assert np.array_equal(planned_heading(pos, heading, speed, turn, target, zones, radius, plane=PLANE, turn_cost=1.0), plan(zones))
    assert np.array_equal(plan(zones[:, :0], radius[:, :0]), np.zeros((1, 2)))
    assert np.array_equal(plan(np.array([[[-1e9, -1e9]]])), np.zeros((1, 2)))  # a parked zone is never in the way
    # flying north at 400 m/s with the target due south: the straight ray south is free, but the
    # left turn round to it (radius 333 m, the short way by wrap_angle's convention) sweeps the
    # zone at (4600, 4600); the planner turns right instead, 5 deg off the bearing
    pos[0, 0], target[0, 0], speed[0, 0], turn[0] = [5000.0, 4000.0], [5000.0, 1000.0], 400.0, 1.2
    got = plan(np.array([[[4600.0, 4600.0]]]), h=np.array([[np.pi / 2, 0.0]]))
    np.testing.assert_allclose(got[0, 0], np.deg2rad(-85.0), atol=1e-6)


def _flown_gap(pos, heading, speed, turn, plan, reach, zones, radius, samples=100):
    """Clearance (r,) in m of the path the planner tests (turn at the limit the short way round,
    then straight), sampled densely: an independent check of its chords."""
    delta = wrap_angle(plan - heading)
    t_turn = np.abs(delta) / turn
    arc = np.linspace(0.0, 1.0, samples)[:, None]
    h = heading + delta * arc  # (S, r)
    step_len = speed * t_turn / samples
    p = pos + np.cumsum(np.stack([step_len * np.cos(h), step_len * np.sin(h)], axis=-1), axis=0)  # (S, r, 2)
    line = p[-1] + (reach * arc)[..., None] * np.stack([np.cos(plan), np.sin(plan)], axis=-1)
    path = np.concatenate([pos[None], p, line])  # (2S + 1, r, 2)
    rel = path[:, :, None, :] - zones[None]
    return (np.hypot(rel[..., 0], rel[..., 1]) - radius[None]).min(axis=(0, 2))


def test_planned_paths_are_free_and_closest_to_the_bearing():
    rng = np.random.default_rng(3)
    k, n, m = 150, 3, 10
    pos = rng.uniform([500, 500], [9500, 7500], (k, n, 2))
    target = rng.uniform([500, 500], [9500, 7500], (k, n, 2))
    heading, speed = rng.uniform(-np.pi, np.pi, (k, n)), rng.uniform(100, 500, (k, n))
    turn = np.array([0.6, 1.2, 1.2])
    zones, radius = rng.uniform([0, 0], [10_000, 8_000], (k, m, 2)), rng.uniform(100, 400, (k, m))
    plan = planned_heading(pos, heading, speed, turn, target, zones, radius, plane=PLANE)
    flat = lambda x: x.reshape(k * n, *x.shape[2:])  # noqa: E731
    p, h, v, w = flat(pos), flat(heading), flat(speed), np.broadcast_to(turn, (k, n)).reshape(-1)
    z, r = np.repeat(zones, n, axis=0), np.repeat(radius, n, axis=0)
    bearing = np.arctan2(*flat(target - pos)[:, ::-1].T)
    reach = np.clip(np.hypot(*flat(target - pos).T), PLAN_MIN_REACH, PLAN_REACH)
    tol = 0.14 * v / w + 15.0  # a 60-degree chord lies within 0.134 v / omega of its arc; sampling
    got = _flown_gap(p, h, v, w, flat(plan), reach, z, r)
    off = np.abs(wrap_angle(flat(plan) - bearing))
    ok = got >= PLAN_MARGIN - tol
    assert ok.mean() > 0.85 and (off > 1e-3).mean() > 0.2  # most UAVs plan a free path, many round a zone
    for step in range(int(round(np.rad2deg(off.max()) / 5))):  # no clearly free heading nearer the bearing was passed over
        for sign in (1.0, -1.0):
            cand = bearing + sign * np.deg2rad(5.0 * step)
            nearer = np.deg2rad(5.0 * step) < off - 1e-3  # float32 bearings
            clear = _flown_gap(p, h, v, w, cand, reach, z, r) >= PLAN_MARGIN + tol
            assert not (nearer & ok & clear & _ends_inside(p, h, v, w, cand, reach)).any()


def _ends_inside(pos, heading, speed, turn, plan, reach):
    delta = wrap_angle(plan - heading)
    rho = speed / turn * np.sign(np.where(delta >= 0, 1.0, -1.0))
    cx, cy = pos[:, 0] - rho * np.sin(heading), pos[:, 1] + rho * np.cos(heading)
    ex, ey = cx + rho * np.sin(heading + delta) + reach * np.cos(plan), cy - rho * np.cos(heading + delta) + reach * np.sin(plan)
    return (ex >= 10.0) & (ex <= PLANE[0] - 10.0) & (ey >= 10.0) & (ey <= PLANE[1] - 10.0)


def test_plan_observation_columns():
    env = make_env(observation="relative-tgo-plan", plan_target="leader", plan_turn_cost=0.0)  # session 30's planner
    obs = env.reset(scenario=scenario())  # leader east at (5000, 4000), zone 1.5 km ahead, wingman 300 m behind
    assert obs.shape == (1, 2, 14) and obs_fields("relative-tgo-plan")[1][-2:] == ("plan_cos", "plan_sin")
    np.testing.assert_allclose(obs[0, :, 12:14], [[np.cos(np.deg2rad(15)), np.sin(np.deg2rad(15))], [1.0, 0.0]], atol=1e-6)
    np.testing.assert_array_equal(obs[..., :12], make_env(observation="relative-tgo").reset(scenario=scenario()))
    # env.plan_target = "goal": the wingman (4700, 4000) plans toward the goal as the leader does, its
    # 2 km ray 1.8 km from the zone's centre: asin(350 / 1800) = 11.2 deg -> 15 deg, the leader's column unchanged
    goal_obs = make_env(observation="relative-tgo-plan", plan_target="goal").reset(scenario=scenario())
    np.testing.assert_allclose(goal_obs[0, :, 12:14], [[np.cos(np.deg2rad(15)), np.sin(np.deg2rad(15))]] * 2, atol=1e-6)
    np.testing.assert_array_equal(goal_obs[0, 0], obs[0, 0])
    # "relative-tgo-plan-ttc": the leader, 1500 - 350 m from the zone's kept circle at 150 m/s, has
    # 7.67 s (column 1 - 7.67 / 10); the wingman 300 m further back 9.67 s
    ttc = make_env(observation="relative-tgo-plan-ttc", plan_target="leader", plan_turn_cost=0.0).reset(scenario=scenario())
    assert ttc.shape == (1, 2, 15) and obs_fields("relative-tgo-plan-ttc")[0][-3:] == ("plan_cos", "plan_sin", "plan_ttc")
    np.testing.assert_array_equal(ttc[..., :14], obs)
    np.testing.assert_allclose(ttc[0, :, 14], [1.0 - 1150.0 / 150.0 / 10.0, 1.0 - 1450.0 / 150.0 / 10.0], atol=1e-6)
    env = make_env(n_envs=16, wingmen=3, observation="relative-tgo-plan-ttc", obstacles=1, obstacles_max=10, scenario="random")
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):
        res = env.step(rng.uniform(-1, 1, (16, 4, 2)))
        assert np.isfinite(res.obs).all() and np.abs(res.obs).max() <= OBS_BOUND
        np.testing.assert_allclose(np.hypot(res.obs[..., 12], res.obs[..., 13]), 1.0, atol=1e-5)
        assert (res.obs[..., 14] >= 0.0).all() and (res.obs[..., 14] <= 1.0).all()


def test_time_to_zone_along_the_heading():
    # a zone of radius 200 m at (2000, 0), margin 150 m: straight at it 1650 m to go at 100 m/s;
    # 30 deg off the line misses it (2000 sin 30 deg = 1000 m > 350 m); inside the margin 0; behind inf
    pos = np.array([[[0.0, 0.0], [0.0, 0.0], [1800.0, 0.0], [2500.0, 0.0], [0.0, 300.0]]])
    heading = np.array([[0.0, np.pi / 6, 0.0, 0.0, 0.0]])
    zones, radius = np.array([[[2000.0, 0.0]]]), np.array([[200.0]])
    got = time_to_zone(pos, heading, np.full((1, 5), 100.0), zones, radius, margin=150.0)
    # the last UAV flies 300 m beside the centre: it enters the kept circle sqrt(350^2 - 300^2) m short of abeam
    np.testing.assert_allclose(got[0], [16.5, np.inf, 0.0, np.inf, (2000.0 - np.sqrt(350.0 ** 2 - 300.0 ** 2)) / 100.0])
    assert np.isinf(time_to_zone(pos, heading, np.full((1, 5), 100.0), zones[:, :0], radius[:, :0])).all()


def test_goal_wait_turns_an_early_wingman_by_its_wait_angle():
    # no zone; the leader 3 km from the goal at 150 m/s: t_go 20 s. Wingman 1 at (5000, 3000),
    # 3162 m from the goal at 400 m/s, is early: it closes at 3162 / 20 = 158 m/s if it flies
    # arccos(158 / 400) = 66.7 deg off its bearing (18.4 deg), to its heading's side (right):
    # -48.3 deg. Wingman 2, 3.3 km out at 150 m/s (22 s), is late and plans straight at the goal.
    place = scenario(obstacles=[], wingmen=[{"x": 5000.0, "y": 3000.0, "heading": 0.0, "speed": 400.0},
                                            {"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0}])
    rel = {t: make_env(observation="relative-tgo-plan", wingmen=2, plan_target=t).reset(scenario=place)[0, :, 12:14]
           for t in ("goal", "goal-wait")}
    bearing = np.arctan2(1000.0, 3000.0)
    wait = np.arccos(np.hypot(3000.0, 1000.0) / 20.0 / 400.0)
    np.testing.assert_allclose(rel["goal"][1], [np.cos(bearing), np.sin(bearing)], atol=1e-6)
    np.testing.assert_allclose(rel["goal-wait"][1], [np.cos(bearing - wait), np.sin(bearing - wait)], atol=1e-6)
    np.testing.assert_array_equal(rel["goal-wait"][[0, 2]], rel["goal"][[0, 2]])
    np.testing.assert_allclose(rel["goal"][[0, 2]], [[1.0, 0.0]] * 2, atol=1e-6)
    # once the leader is in (t_go 0) nobody waits; flying at the angle closes at the leader's pace
    assert wait_angle(np.array(3000.0), np.array(300.0), np.array(0.0)) == 0.0
    np.testing.assert_allclose(300.0 * np.cos(wait_angle(np.array(3000.0), np.array(300.0), np.array(20.0))), 150.0)


def test_slot_target_steers_each_wingman_to_its_own_slot_then_to_the_goal():
    # no zone; N = 3, so slot k is the leader + 300 m at (k - 1) 120 deg: wingman 1 (4700, 4000)
    # has its slot (5300, 4000) dead ahead; wingman 2 (4700, 3000) its slot (4850, 4259.8) at
    # atan2(1259.8, 150) = 83.2 deg to its left. Once the leader is in, both plan to the goal.
    place = scenario(obstacles=[], wingmen=[{"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
                                            {"x": 4700.0, "y": 3000.0, "heading": 0.0, "speed": 150.0}])
    env = make_env(observation="relative-tgo-plan", wingmen=2, plan_target="slot", auto_reset=False)
    rel = env.reset(scenario=place)[0, :, 12:14]
    to_slot = np.arctan2(300.0 * np.sin(2 * np.pi / 3) + 1000.0, 300.0 * np.cos(2 * np.pi / 3) + 300.0)
    np.testing.assert_allclose(rel, [[1.0, 0.0], [1.0, 0.0], [np.cos(to_slot), np.sin(to_slot)]], atol=1e-6)
    goal_rel = make_env(observation="relative-tgo-plan", wingmen=2, plan_target="goal").reset(scenario=place)[0, :, 12:14]
    assert not np.allclose(goal_rel[2], rel[2], atol=0.1)  # "goal" sends wingman 2 elsewhere
    # the leader 1 m outside the goal circle arrives in one step; the wingmen then plan to the goal
    env.reset(scenario={**place, "leader": {"x": 7599.0, "y": 4000.0, "heading": 0.0, "speed": 150.0}})
    res = env.step(np.zeros((1, 3, 2), dtype=np.float32))
    assert env.arrived[0, 0] and not env.arrived[0, 1:].any()
    to_goal = np.arctan2(4000.0 - env.pos[0, 1:, 1], 8000.0 - env.pos[0, 1:, 0]) - env.heading[0, 1:]
    np.testing.assert_allclose(res.next_obs[0, 1:, 12:14], np.stack([np.cos(to_goal), np.sin(to_goal)], axis=-1), atol=1e-5)


def test_slot_clear_falls_back_to_goal_wait_where_the_slot_is_near_a_zone():
    # the zone at (4850, 4300), radius 100, holds wingman 2's slot (4850, 4259.8); wingman 1's
    # slot (5300, 4000) is 300 m from its centre, 50 m beyond the 150 m margin: wingman 1 plans
    # as with "slot", wingman 2 as with "goal-wait" (the goal: it is not early)
    place = scenario(obstacles=[{"x": 4850.0, "y": 4300.0, "radius": 100.0}],
                     wingmen=[{"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
                              {"x": 4700.0, "y": 3000.0, "heading": 0.0, "speed": 150.0}])
    rel = {t: make_env(observation="relative-tgo-plan", wingmen=2, plan_target=t).reset(scenario=place)[0, :, 12:14]
           for t in ("slot", "slot-clear", "goal-wait")}
    np.testing.assert_array_equal(rel["slot-clear"][:2], rel["slot"][:2])
    np.testing.assert_array_equal(rel["slot-clear"][2], rel["goal-wait"][2])
    assert not np.allclose(rel["slot"][2], rel["goal-wait"][2], atol=0.1)
    to_goal = np.arctan2(1000.0, 3300.0)
    np.testing.assert_allclose(rel["slot-clear"][2], [np.cos(to_goal), np.sin(to_goal)], atol=1e-6)


def test_goal_wait_track_waits_on_the_side_of_the_leaders_track_whatever_the_heading():
    # the early wingman of the goal-wait test, heading north now: "goal-wait" turns its goal to the
    # side it heads (left, +66.7 deg off the bearing), "goal-wait-track" to the side of the leader's
    # track y = 4000 it is on (right, below it), as "goal-wait" did heading east; the late one is the same
    place = scenario(obstacles=[], wingmen=[{"x": 5000.0, "y": 3000.0, "heading": np.pi / 2, "speed": 400.0},
                                            {"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0}])
    rel = {t: make_env(observation="relative-tgo-plan", wingmen=2, plan_target=t).reset(scenario=place)[0, :, 12:14]
           for t in ("goal-wait", "goal-wait-track")}
    bearing, wait = np.arctan2(1000.0, 3000.0), np.arccos(np.hypot(3000.0, 1000.0) / 20.0 / 400.0)
    own = np.pi / 2
    np.testing.assert_allclose(rel["goal-wait"][1], [np.cos(bearing + wait - own), np.sin(bearing + wait - own)], atol=1e-6)
    np.testing.assert_allclose(rel["goal-wait-track"][1], [np.cos(bearing - wait - own), np.sin(bearing - wait - own)], atol=1e-6)
    np.testing.assert_array_equal(rel["goal-wait-track"][[0, 2]], rel["goal-wait"][[0, 2]])


def test_hold_side_keeps_its_side_until_the_heading_passes_the_other_sides_target():
    # held: none yet (takes the heading's side), +1 with the heading 10 deg right of the bearing
    # (kept: -10 deg is not beyond the other target at -30 deg), +1 at -40 deg (flips), -1 at +20 deg
    # (kept), and with no wait (not early) the heading's side as "goal-wait" has it
    held = np.array([[0.0, 1.0, 1.0, -1.0, 1.0]])
    side = np.array([[-1.0, -1.0, -1.0, 1.0, -1.0]])
    err = np.radians([[-5.0, -10.0, -40.0, 20.0, -1.0]])
    wait = np.radians([[30.0, 30.0, 30.0, 30.0, 0.0]])
    np.testing.assert_array_equal(hold_side(held, side, err, wait), [[-1.0, 1.0, -1.0, -1.0, -1.0]])


def test_goal_wait_hold_does_not_flip_when_the_heading_crosses_the_bearing():
    # the early wingman of the goal-wait test (bearing 18.4 deg, wait angle 66.7 deg) heading east
    # waits to the right; turned to 10 deg left of its bearing, "goal-wait" flips its target to the
    # left, "goal-wait-hold" keeps the right; turned past the left target it flips; a new episode forgets
    place = scenario(obstacles=[], wingmen=[{"x": 5000.0, "y": 3000.0, "heading": 0.0, "speed": 400.0},
                                            {"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0}])
    bearing, wait = np.arctan2(1000.0, 3000.0), np.arccos(np.hypot(3000.0, 1000.0) / 20.0 / 400.0)
    envs = {t: make_env(observation="relative-tgo-plan", wingmen=2, plan_target=t, auto_reset=False)
            for t in ("goal-wait", "goal-wait-hold")}
    first = {t: e.reset(scenario=place)[0, :, 12:14] for t, e in envs.items()}
    np.testing.assert_array_equal(first["goal-wait-hold"], first["goal-wait"])
    np.testing.assert_array_equal(envs["goal-wait-hold"].wait_side, [[-1.0, 1.0]])  # the late one heads at the goal: err 0, +1
    planned = {}
    for own in (bearing + np.radians(10.0), bearing + wait + np.radians(5.0)):
        for t, e in envs.items():
            e.heading[0, 1] = own
            planned[t] = np.arctan2(*e._observe()[0, 1, 12:14][::-1]) + own  # planned heading, rad
        np.testing.assert_allclose(wrap_angle(planned["goal-wait"] - bearing), wait, atol=1e-6)  # left, both times
        kept = own < bearing + wait
        np.testing.assert_allclose(wrap_angle(planned["goal-wait-hold"] - bearing), -wait if kept else wait, atol=1e-6)
    assert envs["goal-wait-hold"].wait_side[0, 0] == 1.0
    envs["goal-wait-hold"].reset(scenario=place)
    assert envs["goal-wait-hold"].wait_side[0, 0] == -1.0


def test_plan_saturate_reads_a_heading_behind_as_a_full_turn_to_its_side():
    # no zone, goal due east. The leader heads 180 - 17.2 deg (west-north-west): its planned heading
    # (the bearing, 0) is 162.8 deg to its right: cos -0.955, sin -0.296, and with env.plan_saturate
    # sin -1 (turn right at full strength, the planner's arc's side); mirrored heading, +1. The
    # wingman heads at the goal: cos 1, sin 0 either way; every other column is unchanged.
    for own, side in ((np.pi - 0.3, -1.0), (-(np.pi - 0.3), 1.0)):
        place = scenario(obstacles=[], leader={"x": 5000.0, "y": 4000.0, "heading": own, "speed": 150.0},
                         wingmen=[{"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0}])
        plain = make_env(observation="relative-tgo-plan-ttc", plan_target="goal").reset(scenario=place)[0]
        sat = make_env(observation="relative-tgo-plan-ttc", plan_target="goal", plan_saturate=True).reset(scenario=place)[0]
        np.testing.assert_allclose(plain[0, 12:14], [-np.cos(0.3), side * np.sin(0.3)], atol=1e-6)
        np.testing.assert_allclose(sat[0, 12:14], [-np.cos(0.3), side], atol=1e-6)
        np.testing.assert_allclose(sat[1, 12:14], [1.0, 0.0], atol=1e-6)
        np.testing.assert_array_equal(np.delete(sat, 13, axis=1), np.delete(plain, 13, axis=1))
        np.testing.assert_array_equal(sat[1], plain[1])
