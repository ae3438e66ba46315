"""The local planner and the "relative-tgo-plan" observation (docs/model.md deviation 38)."""

from __future__ import annotations

import numpy as np

from swarmctl.env.geometry import segment_distance, wrap_angle
from swarmctl.env.observations import OBS_BOUND, obs_fields
from swarmctl.env.planner import PLAN_MARGIN, PLAN_MIN_REACH, PLAN_REACH, planned_heading
from tests.helpers import make_env, scenario

PLANE = (10_000.0, 8_000.0)


def test_planner_goes_straight_when_free_and_round_a_zone_in_the_way():
    pos = np.array([[[5000.0, 4000.0], [4700.0, 4000.0]]])
    target = np.array([[[8000.0, 4000.0], [5000.0, 4000.0]]])
    zones, radius = np.array([[[6500.0, 4000.0]]]), np.array([[200.0]])
    plan = planned_heading(pos, target, zones, radius, plane=PLANE)
    # the leader's ray (2 km) needs 350 m beside a centre 1.5 km ahead: asin(350 / 1500) = 13.5 deg -> 15 deg
    np.testing.assert_allclose(plan[0], [np.deg2rad(15.0), 0.0], atol=1e-12)
    assert np.array_equal(planned_heading(pos, target, zones[:, :0], radius[:, :0], plane=PLANE), np.zeros((1, 2)))
    # a zone parked far off the plane is never in the way
    parked = np.array([[[-1e9, -1e9]]])
    assert np.array_equal(planned_heading(pos, target, parked, radius, plane=PLANE), np.zeros((1, 2)))


def test_planned_rays_are_free_and_closest_to_the_bearing():
    rng = np.random.default_rng(3)
    k, n, m = 200, 3, 10
    pos = rng.uniform([500, 500], [9500, 7500], (k, n, 2))
    target = rng.uniform([500, 500], [9500, 7500], (k, n, 2))
    zones, radius = rng.uniform([0, 0], [10_000, 8_000], (k, m, 2)), rng.uniform(100, 400, (k, m))
    plan = planned_heading(pos, target, zones, radius, plane=PLANE)
    bearing = np.arctan2(*(target - pos)[..., ::-1].transpose(2, 0, 1))
    reach = np.clip(np.hypot(*(target - pos).transpose(2, 0, 1)), PLAN_MIN_REACH, PLAN_REACH)

    def gap(h):
        end = pos + reach[..., None] * np.stack([np.cos(h), np.sin(h)], axis=-1)
        c = zones[:, None]
        return (segment_distance(pos[:, :, None] - c, end[:, :, None] - c) - radius[:, None]).min(-1), end

    g, end = gap(plan)
    inside = (end >= 0).all(-1) & (end[..., 0] <= PLANE[0]) & (end[..., 1] <= PLANE[1])
    ok = (g >= PLAN_MARGIN) & inside
    assert ok.mean() > 0.9  # most UAVs have a free heading; the planned one is free
    off = np.abs(wrap_angle(plan - bearing))
    # no free heading closer to the bearing was passed over (checked on a 5-degree grid)
    for step in range(int(round(np.rad2deg(off.max()) / 5))):
        for sign in (1.0, -1.0):
            h = bearing + sign * np.deg2rad(5.0 * step)
            gh, eh = gap(h)
            free = (gh >= PLAN_MARGIN) & (eh >= 0).all(-1) & (eh[..., 0] <= PLANE[0]) & (eh[..., 1] <= PLANE[1])
            assert not (free & ok & (np.deg2rad(5.0 * step) < off - 1e-9)).any()


def test_plan_observation_columns():
    env = make_env(observation="relative-tgo-plan")
    obs = env.reset(scenario=scenario())  # leader east at (5000, 4000), zone 1.5 km ahead, wingman 300 m behind
    assert obs.shape == (1, 2, 14) and obs_fields("relative-tgo-plan")[1][-2:] == ("plan_cos", "plan_sin")
    np.testing.assert_allclose(obs[0, :, 12:14], [[np.cos(np.deg2rad(15)), np.sin(np.deg2rad(15))], [1.0, 0.0]], atol=1e-6)
    np.testing.assert_array_equal(obs[..., :12], make_env(observation="relative-tgo").reset(scenario=scenario()))
    env = make_env(n_envs=16, wingmen=3, observation="relative-tgo-plan", obstacles=1, obstacles_max=10, scenario="random")
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):
        res = env.step(rng.uniform(-1, 1, (16, 4, 2)))
        assert np.isfinite(res.obs).all() and np.abs(res.obs).max() <= OBS_BOUND
        np.testing.assert_allclose(np.hypot(res.obs[..., 12], res.obs[..., 13]), 1.0, atol=1e-5)
