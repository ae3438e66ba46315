"""Mirror augmentation (`sac.mirror`): the reflection y -> H - y is an exact symmetry of the
one-wingman task, so a reflected transition is one the env really produces, reward for reward."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmctl.cli import app
from swarmctl.config import Config, load_config
from swarmctl.errors import ConfigError
from swarmctl.learner.mirror import Mirror
from swarmctl.learner.replay import ReplaySample
from swarmctl.training import resolve_algo
from tests.helpers import make_env

H = Config().env.height
PLACED = {
    "leader": {"x": 3500.0, "y": 2700.0, "heading": 1.2, "speed": 150.0},
    "wingmen": [{"x": 4300.0, "y": 2550.0, "heading": 2.0, "speed": 300.0}],
    "goal": {"x": 4200.0, "y": 6200.0},
    "obstacles": [{"x": 3600.0, "y": 3900.0, "radius": 200.0}, {"x": 4700.0, "y": 4800.0, "radius": 250.0}],
}


def reflected(scenario: dict) -> dict:
    """The placement mirrored across y = H / 2 (headings change sign)."""
    uav = lambda u: {**u, "y": H - u["y"], "heading": -u["heading"]}  # noqa: E731
    return {"leader": uav(scenario["leader"]), "wingmen": [uav(w) for w in scenario["wingmen"]],
            "goal": {**scenario["goal"], "y": H - scenario["goal"]["y"]},
            "obstacles": [{**o, "y": H - o["y"]} for o in scenario["obstacles"]]}


@pytest.mark.parametrize("observation", ["relative-tgo", "paper", "relative", "relative-tgo2"])
def test_the_reflection_is_an_exact_symmetry_of_the_env(observation):
    env, twin = make_env(observation=observation, auto_reset=False), make_env(observation=observation, auto_reset=False)
    m = Mirror.for_env(env.cfg)
    obs, obs_m = env.reset(scenario=PLACED), twin.reset(scenario=reflected(PLACED))
    rng = np.random.default_rng(3)
    steps = 0
    while not env.done.all():
        np.testing.assert_allclose(m.reflect(obs, np.zeros((1, 2, 2)))[0], obs_m, atol=2e-6)
        action = rng.uniform(-1, 1, (1, 2, 2))
        res, res_m = env.step(action), twin.step(m.reflect(obs, action)[1])
        np.testing.assert_allclose(res.reward, res_m.reward, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(res.terminated, res_m.terminated)
        np.testing.assert_array_equal(res.truncated, res_m.truncated)
        obs, obs_m, steps = res.next_obs, res_m.next_obs, steps + 1
    assert twin.done.all() and steps > 10
    assert np.abs(obs[..., 1]).max() > 0  # the placement is not on the axis: the test can fail


def test_apply_reflects_about_half_the_rows_and_keeps_rewards():
    m = Mirror.for_env(replace(Config().env, observation="relative-tgo"))  # the planner's layouts are not mirrored
    rng = np.random.default_rng(0)
    b, n, d = 4000, 2, m.obs.shape[1]
    sample = ReplaySample(obs=rng.normal(size=(b, n, d)).astype(np.float32), action=rng.uniform(-1, 1, (b, n, 2)).astype(np.float32),
                          reward=rng.normal(size=(b, n)), next_obs=rng.normal(size=(b, n, d)).astype(np.float32),
                          terminated=np.zeros((b, n), bool), truncated=np.zeros(b, bool), valid=np.ones((b, n), bool))
    out = m.apply(sample, np.random.default_rng(1))
    flipped = out.action[:, 0, 1] != sample.action[:, 0, 1]
    assert 0.45 < flipped.mean() < 0.55
    np.testing.assert_array_equal(out.obs[flipped], sample.obs[flipped] * m.obs)
    np.testing.assert_array_equal(out.next_obs[flipped], sample.next_obs[flipped] * m.obs)
    np.testing.assert_array_equal(out.obs[~flipped], sample.obs[~flipped])
    np.testing.assert_array_equal(out.action[:, :, 0], sample.action[:, :, 0])
    assert out.reward is sample.reward and out.obs.dtype == np.float32
    np.testing.assert_array_equal(m.apply(out, np.random.default_rng(1)).obs, sample.obs)  # an involution, row by row


def test_mirror_is_refused_where_the_task_is_not_symmetric():
    cfg = load_config(None, ["env.observation=relative-tgo"])
    on = lambda **env: cfg.__class__(env=cfg.env.__class__(**{**vars(cfg.env), **env}), sac=cfg.sac.__class__(**{**vars(cfg.sac), "mirror": True}))  # noqa: E731
    with pytest.raises(ConfigError, match="env.wingmen = 1"):
        resolve_algo(on(wingmen=2), "masac-ca")
    with pytest.raises(ConfigError, match="observations"):
        resolve_algo(on(), "masac-ca+")  # the slot-aware layout
    with pytest.raises(ConfigError, match="relative-tgo-plan-ttc"):
        resolve_algo(Config().__class__(sac=cfg.sac.__class__(**{**vars(cfg.sac), "mirror": True})), "masac-ca")  # the built-in planner layout
    assert resolve_algo(on(), "masac-ca").sac.mirror


def test_train_with_mirror_and_its_bad_input(tmp_path):
    runner = CliRunner()
    small = ["--set", "sac.hidden=[32, 32]", "--set", "sac.batch_size=32", "--set", "train.learning_starts=32", "--set", "env.observation=relative-tgo"]
    r = runner.invoke(app, ["train", "--episodes", "3", "--run", str(tmp_path / "m"), "--set", "sac.mirror=true", *small])
    assert r.exit_code == 0, r.output
    assert "mirror = true" in (tmp_path / "m" / "config.toml").read_text()
    r = runner.invoke(app, ["train", "--episodes", "3", "--wingmen", "2", "--run", str(tmp_path / "bad"), "--set", "sac.mirror=true", *small])
    assert r.exit_code == 2 and not (tmp_path / "bad").exists()
    errors = [line for line in r.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "sac.mirror" in errors[0], r.output


def test_arrival_rewards_are_symmetric_too():
    """A steering controller flies both UAVs to the goal, so the arrival, window and
    termination terms are exercised as well (random actions end in a collision)."""
    env, twin = (make_env(auto_reset=False, obstacles=0, observation="relative-tgo") for _ in range(2))
    m = Mirror.for_env(env.cfg)
    placed = {**PLACED, "obstacles": []}
    obs, obs_m = env.reset(scenario=placed), twin.reset(scenario=reflected(placed))
    total = 0.0
    while not env.done.all():
        goal_left = obs[..., 5]  # body-frame "left" of the goal ("relative-tgo"): turn toward it
        action = np.stack([np.full_like(goal_left, 0.2), np.clip(5.0 * goal_left, -1, 1)], axis=-1).astype(np.float64)
        res, res_m = env.step(action), twin.step(m.reflect(obs, action)[1])
        np.testing.assert_allclose(res.reward, res_m.reward, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(res.terms, res_m.terms, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(m.reflect(res.next_obs, action)[0], res_m.next_obs, atol=2e-6)
        obs, obs_m, total = res.next_obs, res_m.next_obs, total + float(res.reward.sum())
        if res.episodes is not None:
            assert res.episodes.outcome.tolist() == res_m.episodes.outcome.tolist()
            arrived = int(res.episodes.wingmen_arrived[0])
    assert env.arrived.any() and arrived >= 0
