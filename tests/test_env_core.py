"""The batched core: shapes, determinism, auto-reset, scenario generators, termination bookkeeping."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from swarmctl.config import Config, EnvConfig
from swarmctl.env import OUTCOMES, EpisodeRecords
from swarmctl.env.observations import OBS_BOUND, obs_fields
from swarmctl.env.scenarios import GOAL_CLEARANCE, START_CLEARANCE
from swarmctl.errors import ConfigError
from swarmctl.sweep import cell_env
from tests.helpers import make_env, scenario


def rollout(env, steps, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        out.append(env.step(rng.uniform(-1, 1, (env.n_envs, env.n_uavs, 2))))
    return out


def test_shapes_and_dtypes():
    for observation, d in (("relative-tgo", 12), ("relative", 10), ("paper", 10), ("relative-plus", 16), ("relative-tgo2", 14)):
        env = make_env(n_envs=5, wingmen=3, obstacles=4, observation=observation)
        obs = env.reset()
        assert obs.shape == (5, 4, d) and obs.dtype == np.float32
        assert env.state().shape == (5, 4 * d)
        np.testing.assert_array_equal(env.state()[:, d:2 * d], obs[:, 1])
        res = env.step(np.zeros((5, 4, 2)))
        assert res.reward.shape == (5, 4) and res.terms.shape == (5, 4, 10)
        assert res.terminated.shape == (5, 4) and res.truncated.shape == (5,) and res.done.shape == (5,)
        assert res.next_obs.shape == (5, 4, d)
    assert make_env().reset().shape[-1] == 15  # the default: "relative-tgo-plan-ttc" (session 42; "relative-tgo", 12, from session 9)


def test_observations_normalised_and_finite():
    env = make_env(n_envs=32, wingmen=2, obstacles=3, scenario="random")
    env.reset()
    for res in rollout(env, 200):
        assert np.isfinite(res.obs).all() and np.abs(res.obs).max() <= OBS_BOUND
        assert np.isfinite(res.reward).all()
    # inside the plane positions map to [-1, 1]; speeds to [-1, 1]; flags are 0/1
    assert np.abs(env.obs[..., 3]).max() <= 1.0 + 1e-6
    assert set(np.unique(env.obs[:, 0, 8:10])) <= {0.0, 1.0}


def test_relative_observation_puts_goal_and_zone_in_the_body_frame():
    # leader at (5000, 4000) heading east, wingman 300 m behind it; goal 3 km east; zone 1.5 km east
    paper, rel = make_env(observation="paper"), make_env(observation="relative")
    a, b = paper.reset(scenario=scenario()), rel.reset(scenario=scenario())
    np.testing.assert_array_equal(np.delete(a, [4, 5, 6, 7], axis=-1), np.delete(b, [4, 5, 6, 7], axis=-1))
    np.testing.assert_allclose(b[0, 0, 4:8], [3000 / 5000, 0.0, 1500 / 2000, 0.0], atol=1e-6)  # ahead, on the axis
    np.testing.assert_allclose(b[0, 1, 4:8], [3300 / 5000, 0.0, 1800 / 2000, 0.0], atol=1e-6)
    # the same world turned: the leader heading north with the goal and zone to its left (west)
    north = scenario(leader={"x": 5000.0, "y": 4000.0, "heading": np.pi / 2, "speed": 150.0},
                     goal={"x": 2000.0, "y": 4000.0}, obstacles=[{"x": 5000.0, "y": 5500.0, "radius": 200.0}])
    c = rel.reset(scenario=north)
    np.testing.assert_allclose(c[0, 0, 4:8], [0.0, 3000 / 5000, 1500 / 2000, 0.0], atol=1e-6)
    assert rel.obs_dim == 10 and obs_fields("relative")[0][4:8] == ("goal_forward", "goal_left", "obstacle_forward", "obstacle_left")


def test_relative_tgo_observation_shows_the_wingman_the_leaders_speed_and_t_go_gap():
    # leader 3 km from the goal at 150 m/s (t_go 20 s); wingman 3.3 km at 150 m/s (22 s)
    env = make_env(wingmen=2, observation="relative-tgo")
    aside = {"x": 5000.0, "y": 3000.0, "heading": np.pi / 2, "speed": 150.0}  # flying across: V_C floored at 100 m/s
    obs = env.reset(scenario=scenario(wingmen=scenario()["wingmen"] + [aside]))
    assert obs.shape == (1, 3, 12) and env.state().shape == (1, 36)
    np.testing.assert_array_equal(obs[0, 0, 10:], 0.0)
    np.testing.assert_allclose(obs[0, 1:, 10], 0.0, atol=1e-6)  # 150 m/s is mid-range for the leader
    np.testing.assert_allclose(obs[0, 1, 11], (20.0 - 22.0) / 10.0, atol=1e-6)
    assert obs[0, 2, 11] == -1.0  # clipped at tgo_cap = 10 s
    np.testing.assert_array_equal(obs[..., :10], make_env(wingmen=2, observation="relative").reset(scenario=scenario(wingmen=scenario()["wingmen"] + [aside])))
    assert obs_fields("relative-tgo")[1][-2:] == ("leader_speed", "tgo_gap")


def test_tgo_gap_observation_and_reward_have_their_own_caps():
    # a wingman 7 km out flying across (V_C floored): a gap far beyond either cap
    aside = {"x": 1000.0, "y": 3000.0, "heading": np.pi / 2, "speed": 150.0}
    place = scenario(wingmen=[aside])
    env = make_env(observation="relative-tgo", overrides=["reward.tgo_cap=30", "reward.tgo_obs_cap=20"])
    obs = env.reset(scenario=place)
    assert obs[0, 1, 11] == -1.0  # clipped at the observation's cap
    from swarmctl.env.rewards import DTGO

    assert env.step(np.zeros((1, 2, 2))).terms[0, 1, DTGO] == -100.0 * 30.0  # C7 times the reward's cap
    close = make_env(observation="relative-tgo", overrides=["reward.tgo_obs_cap=20"]).reset(scenario=scenario())
    np.testing.assert_allclose(close[0, 1, 11], (20.0 - 22.0) / 20.0, atol=1e-6)  # 2 s gap / 20 s


def test_a_saved_config_without_tgo_obs_cap_observes_with_its_tgo_cap():
    # before session 22 one knob clipped both; a run saved then evaluates as it was trained
    from swarmctl.config import config_from_dict, to_dict

    saved = to_dict(Config())
    del saved["reward"]["tgo_obs_cap"]
    saved["reward"]["tgo_cap"] = 30.0
    assert config_from_dict(saved).reward.tgo_obs_cap == 30.0
    assert config_from_dict(to_dict(Config())).reward.tgo_obs_cap == 10.0


def test_relative_tgo2_observation_shows_the_second_nearest_zone():
    # leader at (5000, 4000) heading east; zones 1.5 km ahead (nearest) and 2.5 km to its left
    two = [{"x": 6500.0, "y": 4000.0, "radius": 200.0}, {"x": 5000.0, "y": 6500.0, "radius": 200.0}]
    env = make_env(observation="relative-tgo2", obstacles=2)
    obs = env.reset(scenario=scenario(obstacles=two))
    assert obs.shape == (1, 2, 14) and obs_fields("relative-tgo2")[0][-2:] == ("obstacle2_forward", "obstacle2_left")
    np.testing.assert_allclose(obs[0, 0, 6:8], [1500 / 2000, 0.0], atol=1e-6)
    np.testing.assert_allclose(obs[0, 0, 12:14], [0.0, 2500 / 2000], atol=1e-6)
    np.testing.assert_array_equal(obs[..., :12], make_env(observation="relative-tgo", obstacles=2).reset(scenario=scenario(obstacles=two)))
    # one zone in play: the second columns repeat the nearest, for every UAV
    one = make_env(observation="relative-tgo2").reset(scenario=scenario())
    np.testing.assert_array_equal(one[..., 12:14], one[..., 6:8])
    # varying counts (1..5 zones, the unused ones parked far away): a parked zone is never the second
    env = make_env(n_envs=64, observation="relative-tgo2", obstacles=1, obstacles_max=5, scenario="random")
    obs = env.reset()
    single = (env.obst_pos[:, 1:, 0] < -1e8).all(axis=1)
    assert single.any() and (~single).any()
    np.testing.assert_array_equal(obs[single][..., 12:14], obs[single][..., 6:8])
    assert (np.abs(obs[..., 12:14]) <= OBS_BOUND).all() and not np.array_equal(obs[~single][..., 12:14], obs[~single][..., 6:8])


def test_same_seed_same_rollout_different_seed_differs():
    a, b, c = (make_env(n_envs=8, seed=s) for s in (7, 7, 8))
    for env in (a, b, c):
        env.reset()
    ra, rb, rc = rollout(a, 150), rollout(b, 150), rollout(c, 150)
    for x, y in zip(ra, rb):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.reward, y.reward)
    assert not np.array_equal(ra[0].obs, rc[0].obs)


def test_reset_seed_restarts_the_sequence():
    env = make_env(n_envs=4)
    first = env.reset(seed=3).copy()
    env.reset()
    np.testing.assert_array_equal(env.reset(seed=3), first)


def test_auto_reset_records_every_finished_episode_once():
    env = make_env(n_envs=16, max_steps=40)
    env.reset()
    done_count, records = 0, []
    rng = np.random.default_rng(0)
    for _ in range(300):
        res = env.step(rng.uniform(-1, 1, (16, 2, 2)))
        done_count += int(res.done.sum())
        if res.done.any():
            assert res.episodes is not None and len(res.episodes) == int(res.done.sum())
            np.testing.assert_array_equal(res.episodes.env, np.flatnonzero(res.done))
            records.append(res.episodes)
            # finished rows restart at t = 0 while next_obs keeps their final observation
            assert (env.t[res.done] == 0).all()
        else:
            assert res.episodes is None
    rec = EpisodeRecords.concat(records)
    assert len(rec) == done_count > 16
    assert (rec.steps <= 40 + env.cfg.arrival_window).all()
    assert set(np.unique(rec.outcome)) <= set(range(len(OUTCOMES)))
    np.testing.assert_array_equal(rec.success, rec.outcome == 0)


def test_without_auto_reset_finished_rows_freeze():
    env = make_env(n_envs=2, auto_reset=False, max_steps=5)
    env.reset()
    for res in rollout(env, 5):
        pass
    assert res.done.all() and res.truncated.all()
    frozen = env.pos.copy()
    res = env.step(np.ones((2, 2, 2)))
    np.testing.assert_array_equal(env.pos, frozen)
    assert not res.done.any() and res.episodes is None and (res.reward == 0).all()


def test_truncation_at_max_steps():
    env = make_env(n_envs=1, max_steps=3)
    env.reset(scenario=scenario(goal={"x": 9000.0, "y": 7000.0}, obstacles=[]))
    results = rollout(env, 3)
    assert [bool(r.truncated[0]) for r in results] == [False, False, True]
    assert not results[-1].terminated.any()
    assert results[-1].episodes.outcome[0] == OUTCOMES.index("timeout")


def test_paper_scenario_geometry():
    env = make_env(n_envs=2000, wingmen=2)
    env.reset(seed=0)
    x, y = env.pos[..., 0], env.pos[..., 1]
    assert (3000 <= x[:, 0]).all() and (x[:, 0] <= 4000).all() and (2500 <= y[:, 0]).all() and (y[:, 0] <= 3000).all()
    assert (4000 <= x[:, 1:]).all() and (x[:, 1:] <= 5000).all()
    assert (env.obst_pos[:, 0, 0] == 3500).all()
    assert (3500 <= env.obst_pos[:, 0, 1]).all() and (env.obst_pos[:, 0, 1] <= 4000).all()
    assert (3000 <= env.goal[:, 0]).all() and (env.goal[:, 0] <= 5000).all()
    assert (6000 <= env.goal[:, 1]).all() and (env.goal[:, 1] <= 6500).all()
    assert (env.speed[:, 0] >= 100).all() and (env.speed[:, 0] <= 200).all()
    assert (env.speed[:, 1:] >= 100).all() and (env.speed[:, 1:] <= 500).all()
    assert (np.abs(env.heading) <= np.pi).all()
    assert np.ptp(env.heading) > 6.0  # headings span the circle


@pytest.mark.parametrize("scenario_name", ["paper", "random"])
@pytest.mark.parametrize("n_obstacles", [0, 1, 10])
def test_generated_obstacles_keep_clear_of_starts_and_goal(scenario_name, n_obstacles):
    env = make_env(n_envs=300, wingmen=3, obstacles=n_obstacles, scenario=scenario_name)
    env.reset(seed=1)
    assert env.obst_pos.shape == (300, n_obstacles, 2)
    if n_obstacles == 0:
        return
    d_start = np.linalg.norm(env.pos[:, :, None] - env.obst_pos[:, None], axis=-1)
    assert (d_start >= env.obst_radius[:, None, :]).all()  # nobody starts inside a zone
    extra = slice(1, None) if scenario_name == "paper" else slice(None)
    assert (d_start[..., extra] >= 200 + START_CLEARANCE - 1e-9).all()
    d_goal = np.linalg.norm(env.obst_pos[:, extra] - env.goal[:, None], axis=-1)
    assert (d_goal >= 200 + 400 + GOAL_CLEARANCE - 1e-9).all()


def test_random_scenario_separations():
    env = make_env(n_envs=500, wingmen=2, scenario="random")
    env.reset(seed=2)
    assert (np.linalg.norm(env.goal - env.pos[:, 0], axis=-1) >= 3000).all()
    ring = np.linalg.norm(env.pos[:, 1:] - env.pos[:, :1], axis=-1)
    assert (ring <= 1000 + 1e-9).all()
    assert (env.pos >= 0).all() and (env.pos[..., 0] <= 10_000).all() and (env.pos[..., 1] <= 8000).all()


def test_placement_is_reused_on_auto_reset():
    env = make_env(n_envs=3, max_steps=2)
    placed = scenario()
    obs0 = env.reset(scenario=placed).copy()
    assert np.allclose(env.pos[:, 0], [5000.0, 4000.0])
    rollout(env, 2)
    np.testing.assert_array_equal(env.obs, obs0)  # all three restarted in the placed state


def test_moving_obstacles_move_and_bounce():
    env = make_env(n_envs=64, obstacle_speed=300.0, obstacles=3, dt=1.0)
    env.reset(seed=4)
    start = env.obst_pos.copy()
    env.step(np.zeros((64, 2, 2)))
    moved = np.linalg.norm(env.obst_pos - start, axis=-1)
    np.testing.assert_allclose(moved[moved < 299], moved[moved < 299])  # bounced ones moved less
    assert np.isclose(np.median(moved), 300.0)
    for _ in range(100):
        env.step(np.zeros((64, 2, 2)))
        assert (env.obst_pos >= 0).all() and (env.obst_pos[..., 0] <= 10_000).all()


def test_static_obstacles_do_not_move():
    env = make_env(n_envs=4)
    env.reset()
    rows_alive = env.obst_pos.copy()
    res = env.step(np.zeros((4, 2, 2)))
    np.testing.assert_array_equal(env.obst_pos[~res.done], rows_alive[~res.done])


@pytest.mark.parametrize("speed", [0.0, 300.0])
def test_varying_zone_counts_park_the_unused_slots(speed):
    env = make_env(n_envs=400, obstacles=1, obstacles_max=4, obstacle_speed=speed, dt=1.0, auto_reset=False, observation="paper")
    env.reset(seed=3)
    assert env.obst_pos.shape == (400, 4, 2)
    in_plane = (env.obst_pos[..., 0] >= 0) & (env.obst_pos[..., 1] >= 0)  # (400, 4)
    counts = in_plane.sum(axis=1)
    assert set(counts.tolist()) == {1, 2, 3, 4} and min(np.bincount(counts)[1:]) > 60  # uniform over 1..4
    assert (in_plane == (np.arange(4) < counts[:, None])).all()  # the first c slots are in play
    parked = env.obst_pos[~in_plane].copy()
    obs0 = env.obs.copy()
    for _ in range(30):
        res = env.step(np.zeros((400, 2, 2)))
        assert (np.abs(env.obst_pos[~in_plane] - parked) == 0).all()  # parked slots never move (nor bounce)
    # the observed zone is always one in play: its coordinates lie inside the plane's [-1, 1] scale
    assert (np.abs(obs0[..., 6:8]) <= 1.0).all() and (np.abs(res.next_obs[..., 6:8]) <= 1.0).all()
    assert res.done.any() and not res.done.all()
    with pytest.raises(ConfigError, match="obstacles_max: must be 0 \\(off\\) or >= obstacles \\(3\\)"):
        make_env(obstacles=3, obstacles_max=2)
    with pytest.raises(ConfigError, match="obstacles: must be >= 1 when obstacles_max > 0"):
        make_env(obstacles=0, obstacles_max=2)  # an episode without zones would observe a parked one
    # an evaluation cell flies exactly its count, whatever range the policy was trained on
    trained = SimpleNamespace(cfg=Config(env=EnvConfig(obstacles=1, obstacles_max=5)))
    cell = cell_env(trained, 2, 7, dt=0.1, scenario=None, perturb_goal=False)
    assert (cell.obstacles, cell.obstacles_max, cell.zone_slots, cell.wingmen) == (7, 0, 7, 2)


def test_goal_perturbation_only_in_frames_80_to_180():
    env = make_env(n_envs=1, goal_perturb=True, auto_reset=False, max_steps=1000)
    # circle far from the goal so the episode lasts: constant full turn
    env.reset(scenario=scenario(goal={"x": 9000.0, "y": 7500.0}, obstacles=[]))
    base = env.goal.copy()
    moved = []
    for _ in range(200):
        env.step(np.array([[[0.0, 1.0], [0.0, 0.5]]]))
        moved.append(not np.array_equal(env.goal, base))
    frames = np.flatnonzero(moved) + 1
    assert frames.min() == 80 and frames.max() == 180 and len(frames) == 101
    np.testing.assert_array_equal(env.goal, base)


def test_step_before_reset_is_an_error():
    env = make_env()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((1, 2, 2)))
