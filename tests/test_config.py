"""Configuration: the packaged defaults equal configs/paper.toml; bad keys and values are named."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmctl.cli import app
from swarmctl.config import Config, config_from_dict, load_config, to_toml
from swarmctl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"


# configs/paper.toml and the built-in defaults differ in the planner's three keys alone (session 42)
PLANNER_DEFAULT = ["env.observation=relative-tgo-plan-ttc", "env.plan_target=goal-wait", "env.plan_turn_cost=1"]
NO_PLANNER = ["env.observation=relative-tgo", "env.plan_target=leader", "env.plan_turn_cost=0"]


def test_paper_toml_is_the_builtin_defaults_without_the_planner():
    assert load_config(PAPER, PLANNER_DEFAULT) == Config() == load_config(None)
    assert load_config(PAPER) == load_config(None, NO_PLANNER) != Config()
    assert Config().env.observation == "relative-tgo-plan-ttc" and load_config(PAPER).env.observation == "relative-tgo"


def test_a_run_saved_before_the_planners_keys_keeps_its_planner():
    data = tomllib.loads(to_toml(load_config(PAPER)))
    del data["env"]["plan_target"], data["env"]["plan_turn_cost"]  # as every run saved before sessions 31 / 34
    assert config_from_dict(data) == load_config(PAPER)  # "leader" and 0, not today's "goal-wait" and 1
    assert config_from_dict(tomllib.loads(to_toml(Config()))) == Config()


def test_paper_values_in_si_units():
    cfg = load_config(PAPER)
    assert cfg.env.obstacle_radius == 200.0 and cfg.env.goal_radius == 400.0  # 20 px, 40 px
    assert cfg.reward.formation_distance == 300.0 and cfg.reward.formation_sigma == 150.0
    assert (cfg.env.leader.speed_min, cfg.env.leader.speed_max) == (100.0, 200.0)
    assert (cfg.env.wingman.accel_max, cfg.env.wingman.turn_rate_max) == (8.0, 1.2)
    assert cfg.sac.gamma == 0.9 and cfg.sac.batch_size == 128 and cfg.train.replay_capacity == 20_000
    unit = load_config(ROOT / "configs" / "unit-weights.toml")
    assert unit.reward.leader.weights.vector() == unit.reward.wingman.weights.vector() == (1.0,) * 10
    assert unit.env == cfg.env and unit.reward.leader.goal_reward == cfg.reward.leader.goal_reward
    mixed = load_config(ROOT / "configs" / "mixed-density.toml")
    assert mixed.env == dataclasses.replace(cfg.env, obstacles_max=5) and mixed.env.zone_slots == 5 and mixed.sac == cfg.sac
    shield = load_config(ROOT / "configs" / "shield.toml")
    assert shield.env == dataclasses.replace(cfg.env, obstacles_max=10, shield_horizon=2.0) and shield.sac == cfg.sac
    planner = load_config(ROOT / "configs" / "planner.toml")
    assert planner.env == dataclasses.replace(cfg.env, wingmen=3, obstacles_max=10, observation="relative-tgo-plan", plan_target="goal-wait",
                                                plan_turn_cost=1.0) and planner.sac == cfg.sac
    fast = load_config(ROOT / "configs" / "fast.toml")
    assert fast.sac == dataclasses.replace(cfg.sac, backward="compiled", bf16=True) and fast.env == Config().env


def test_toml_round_trip():
    cfg = load_config(None, ["env.dt=0.1", "sac.hidden=[64, 32]", "env.scenario=random"])
    again = config_from_dict(tomllib.loads(to_toml(cfg)))
    assert again == cfg
    assert again.sac.hidden == (64, 32) and again.env.scenario == "random"


def test_configs_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Config().env.dt = 2.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "override, key",
    [
        ("env.foo=1", "env.foo"),
        ("env.leader.bogus=1", "env.leader.bogus"),
        ("env.obstacle_radius=-5", "env.obstacle_radius"),
        ("env.leader.speed_min=300", "env.leader.speed_min"),
        ("env.dt=0", "env.dt"),
        ("env.dt=-1", "env.dt"),
        ("env.wingmen=0", "env.wingmen"),
        ("env.scenario=moon", "env.scenario"),
        ("sac.gamma=1.5", "sac.gamma"),
        ("sac.n_step=0", "sac.n_step"),
        ("sac.lr_final=1.5", "sac.lr_final"),
        ("sac.lr_final=-0.1", "sac.lr_final"),
        ("train.snapshot_every=-1", "train.snapshot_every"),
        ("train.seed=-1", "train.seed"),
        ("train.seed=9223372036854775808", "train.seed"),
        ("distributed.transport=pigeon", "distributed.transport"),
        ("reward.leader.collision_penalty=500", "reward.leader.collision_penalty"),
        ("reward.wingman.weights.goal=nan", "reward.wingman.weights.goal"),
        ("env.max_steps=1.5", "env.max_steps"),
        ("env.goal_perturb=3", "env.goal_perturb"),
        ("env.plan_target=wingman", "env.plan_target"),
        ("env=3", "env"),
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert err.value.key == key
    assert str(err.value).startswith(key)


def test_unknown_key_in_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[env]\ndt = 1.0\nspeedd = 3\n")
    with pytest.raises(ConfigError, match=r"env\.speedd: unknown config key"):
        load_config(path)


def test_unknown_section_in_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[nonsense]\na = 1\n")
    with pytest.raises(ConfigError, match="nonsense"):
        load_config(path)


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[env\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(broken)


def test_override_syntax():
    assert load_config(None, ["env.reward=masac"]).env.reward == "masac"
    assert load_config(None, ["env.dt=0.5"]).env.dt == 0.5
    assert load_config(None, ["env.obstacles=3"]).env.obstacles == 3
    with pytest.raises(ConfigError, match="section.key=value"):
        load_config(None, ["env.dt"])


def test_overrides_are_validated_together_in_any_order(tmp_path):
    """sac.bf16 needs a backward other than the default; either order of the two keys works,
    over a file's values too, and the last value of a key wins."""
    for sets in (["sac.bf16=true", "sac.backward=compiled"], ["sac.backward=compiled", "sac.bf16=true"]):
        cfg = load_config(None, sets)
        assert cfg.sac.bf16 and cfg.sac.backward == "compiled"
    path = tmp_path / "c.toml"
    path.write_text('[sac]\nbackward = "autograd"\n[env]\ndt = 0.5\n')
    cfg = load_config(path, ["sac.bf16=true", "env.dt=0.25", "env.dt=0.2"])
    assert cfg.sac.bf16 and cfg.sac.backward == "autograd" and cfg.env.dt == 0.2
    with pytest.raises(ConfigError, match="bf16"):
        load_config(None, ["sac.bf16=true"])


def test_cli_config_prints_resolved_toml():
    result = CliRunner().invoke(app, ["config", "--set", "env.dt=0.25"])
    assert result.exit_code == 0
    assert config_from_dict(tomllib.loads(result.stdout)).env.dt == 0.25


def test_cli_bad_config_is_one_line_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[env]\nobstacle_radius = -1.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "swarmctl", "config", "--config", str(path)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: env.obstacle_radius: must be > 0, got -1.0"]
    assert "Traceback" not in proc.stderr


def test_cli_help_lists_every_command():
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0
    commands = result.stdout.split("Commands")[-1]
    for name in ("train", "eval", "export", "inspect", "plot", "compare", "config"):
        assert name in commands


def test_a_run_saved_before_n_step_existed_keeps_its_one_step_targets():
    data = tomllib.loads(to_toml(Config()))
    assert config_from_dict(data).sac.n_step == Config().sac.n_step == 3
    del data["sac"]["n_step"]  # as every run saved before session 5
    assert config_from_dict(data).sac.n_step == 1
    assert Config().sac.n_step == 3  # the default itself is untouched


def test_a_run_saved_before_the_relative_observation_keeps_the_papers():
    data = tomllib.loads(to_toml(load_config(PAPER)))
    assert config_from_dict(data).env.observation == "relative-tgo"  # the default from session 9 to 41
    del data["env"]["observation"]  # as every run saved before session 6 (the shipped MADDPG until session 12)
    assert config_from_dict(data).env.observation == "paper"
    data["env"]["observation"] = "relative"
    assert config_from_dict(data).env.observation == "relative"


def test_a_run_saved_before_layer_normalised_critics_keeps_plain_ones():
    data = tomllib.loads(to_toml(Config()))
    assert config_from_dict(data).sac.critic_norm is Config().sac.critic_norm is True
    del data["sac"]["critic_norm"]  # as every run saved before session 8 (the shipped baselines until session 12)
    assert config_from_dict(data).sac.critic_norm is False


def test_configfile_imports_on_its_own_and_config_reexports_it():
    """`swarmctl.config` re-exports the TOML helpers lazily: importing `swarmctl.configfile`
    first (as a script might) must not hit an import cycle."""
    code = "import swarmctl.configfile as f; from swarmctl.config import load_config; assert load_config is f.load_config"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
