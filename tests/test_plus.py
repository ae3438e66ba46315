"""masac-ca+ (issue #6, not in the paper): the 16-value "plus" observation, the slot-pull
reward, and the whole path train -> eval with more wingmen -> export -> onnxruntime."""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from typer.testing import CliRunner

from swarmctl.cli import app
from swarmctl.config import TERMS, Config
from swarmctl.env import parallel_env
from swarmctl.env.observations import (LEADER_PLUS, PLAN_PLUS, REL_SCALE, WINGMAN_PLAN_PLUS, WINGMAN_PLUS,
                                       WINGMAN_RELATIVE_PLUS, obs_fields)
from swarmctl.training import resolve_algo
from swarmctl.export import run_exported
from tests.helpers import hand_wrap, make_env, scenario

FOLLOW = TERMS.index("follow")
NOT_FOLLOW = [i for i in range(len(TERMS)) if i != FOLLOW]
SMALL = ["sac.hidden=[32, 32]", "sac.batch_size=32", "train.learning_starts=32"]
runner = CliRunner()

TWO = scenario(
    wingmen=[{"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
             {"x": 5000.0, "y": 3000.0, "heading": 0.0, "speed": 150.0}],
    obstacles=[],
)


def test_plus_observation_values_by_hand():
    env = make_env(wingmen=2, obstacles=0, observation="plus")
    obs = env.reset(scenario=TWO)
    assert obs.shape == (1, 3, 16) and env.state().shape == (1, 48)
    leader, w1, w2 = (5000.0, 4000.0), (4700.0, 4000.0), (5000.0, 3000.0)
    # N = 3: slots at alpha = 0 and 2 pi / 3, D = 300 m from the leader
    q1 = (leader[0] + 300.0, leader[1])
    q2 = (leader[0] + 300.0 * math.cos(2 * math.pi / 3), leader[1] + 300.0 * math.sin(2 * math.pi / 3))
    rel = lambda a, b: [(a[0] - b[0]) / REL_SCALE, (a[1] - b[1]) / REL_SCALE]  # noqa: E731
    np.testing.assert_allclose(obs[0, 1, 10:12], rel(q1, w1), atol=1e-6)
    np.testing.assert_allclose(obs[0, 2, 10:12], rel(q2, w2), atol=1e-6)
    np.testing.assert_allclose(obs[0, 1, 12:14], rel(leader, w1), atol=1e-6)  # nearest of w1: the leader, 300 m
    np.testing.assert_allclose(obs[0, 2, 12:14], rel(leader, w2), atol=1e-6)  # w2: leader 1 km, w1 ~1.04 km
    np.testing.assert_allclose(obs[0, 1:, 14], obs[0, 0, 3])  # leader speed as the leader sees it
    np.testing.assert_allclose(obs[0, 1:, 15], obs[0, 0, 2])
    np.testing.assert_array_equal(obs[0, 0, 10:], 0.0)  # the leader keeps the paper's observation
    paper = make_env(wingmen=2, obstacles=0, observation="paper").reset(scenario=TWO)
    np.testing.assert_array_equal(obs[..., :10], paper)  # the first ten values are the paper's
    assert obs_fields("plus") == (obs_fields("paper")[0] + LEADER_PLUS, obs_fields("paper")[1] + WINGMAN_PLUS)


def test_relative_plus_observation_in_the_wingmans_body_frame():
    """masac-ca+ on the default "relative" layout: the slot and the nearest UAV as (forward,
    left) of the wingman, the leader's heading relative to its own."""
    turned = scenario(wingmen=[{"x": 4700.0, "y": 4000.0, "heading": math.pi / 2, "speed": 150.0},
                               {"x": 5000.0, "y": 3000.0, "heading": -3.0, "speed": 150.0}], obstacles=[])
    env = make_env(wingmen=2, obstacles=0, observation="relative-plus")
    obs = env.reset(scenario=turned)
    assert obs.shape == (1, 3, 16)
    leader, w1, w2 = (5000.0, 4000.0), (4700.0, 4000.0), (5000.0, 3000.0)
    q1 = (leader[0] + 300.0, leader[1])
    # w1 heads north (+y): forward = dy, left = -dx
    np.testing.assert_allclose(obs[0, 1, 10:12], [0.0, -(q1[0] - w1[0]) / REL_SCALE], atol=1e-6)
    np.testing.assert_allclose(obs[0, 1, 12:14], [0.0, -(leader[0] - w1[0]) / REL_SCALE], atol=1e-6)
    c, s = math.cos(-3.0), math.sin(-3.0)  # w2: nearest is the leader, 1 km north
    np.testing.assert_allclose(obs[0, 2, 12:14], [1000.0 * s / REL_SCALE, 1000.0 * c / REL_SCALE], atol=1e-6)
    lead_heading = env.heading[0, 0]
    np.testing.assert_allclose(obs[0, 1, 15], hand_wrap(lead_heading - math.pi / 2) / math.pi, atol=1e-6)
    np.testing.assert_allclose(obs[0, 2, 15], hand_wrap(lead_heading + 3.0) / math.pi, atol=1e-6)
    np.testing.assert_allclose(obs[0, 1:, 14], obs[0, 0, 3])
    np.testing.assert_array_equal(obs[0, 0, 10:], 0.0)
    relative = make_env(wingmen=2, obstacles=0, observation="relative").reset(scenario=turned)
    np.testing.assert_array_equal(obs[..., :10], relative)  # the first ten values are the "relative" layout's
    assert obs_fields("relative-plus")[1] == obs_fields("relative")[1] + WINGMAN_RELATIVE_PLUS
    # masac-ca+ picks the 16-value layout that extends the configured one
    assert resolve_algo(Config(env=replace(Config().env, observation="relative-tgo")), "masac-ca+").env.observation == "relative-plus"
    assert resolve_algo(Config(), "masac-ca+").env.observation == "relative-tgo-plan-ttc-plus"  # the planner default (session 42)
    paper = Config(env=replace(Config().env, observation="paper"))
    assert resolve_algo(paper, "masac-ca+").env.observation == "plus"
    assert resolve_algo(paper, "masac").env == replace(paper.env, reward="masac")


def test_plan_plus_observation_is_the_planner_layout_and_the_body_frame_slot():
    """masac-ca+ on the planner layout (session 38): the 15 "relative-tgo-plan-ttc" values, then
    "relative-plus"'s slot, nearest UAV and relative leader heading (its hand-checked columns
    10-13 and 15), zeros for the leader; picked by resolve_algo from the planner layout."""
    placed = scenario(wingmen=[{"x": 4700.0, "y": 4000.0, "heading": math.pi / 2, "speed": 150.0},
                               {"x": 5000.0, "y": 3000.0, "heading": -3.0, "speed": 150.0}],
                      obstacles=[{"x": 6500.0, "y": 4000.0, "radius": 400.0}])
    kw = dict(wingmen=2, obstacles=1, plan_target="goal-wait")
    obs = make_env(observation=PLAN_PLUS, **kw).reset(scenario=placed)
    assert obs.shape == (1, 3, 20) and obs_fields(PLAN_PLUS)[1] == obs_fields("relative-tgo-plan-ttc")[1] + WINGMAN_PLAN_PLUS
    np.testing.assert_array_equal(obs[..., :15], make_env(observation="relative-tgo-plan-ttc", **kw).reset(scenario=placed))
    plus = make_env(observation="relative-plus", **kw).reset(scenario=placed)
    np.testing.assert_array_equal(obs[:, 1:, 15:19], plus[:, 1:, 10:14])
    np.testing.assert_array_equal(obs[:, 1:, 19], plus[:, 1:, 15])
    np.testing.assert_array_equal(obs[0, 0, 15:], 0.0)
    assert np.abs(obs[0, 1:, 15:19]).max() > 0.05  # the wingmen do see their slots and neighbours
    planner = Config(env=replace(Config().env, observation="relative-tgo-plan-ttc"))
    assert resolve_algo(planner, "masac-ca+").env.observation == PLAN_PLUS
    assert resolve_algo(planner, "masac-ca").env.observation == "relative-tgo-plan-ttc"


def test_slot_pull_adds_to_follow_only_for_wingmen():
    plus = make_env(wingmen=2, obstacles=0, observation="plus", reward="masac-ca+")
    paper = make_env(wingmen=2, obstacles=0)
    plus.reset(scenario=TWO)
    paper.reset(scenario=TWO)
    actions = np.zeros((1, 3, 2))
    a, b = plus.step(actions), paper.step(actions)
    diff = a.terms - b.terms
    assert np.count_nonzero(diff[..., NOT_FOLLOW]) == 0
    assert diff[0, 0, FOLLOW] == 0.0
    slot_dist = np.hypot(*(plus.pos[0, :1] + plus.slot_offset - plus.pos[0, 1:]).T)
    np.testing.assert_allclose(diff[0, 1:, FOLLOW], -Config().reward.slot_shaping * slot_dist, rtol=1e-9)
    assert (diff[0, 1:, FOLLOW] < 0).all()


def test_slot_zone_gate_drops_the_pull_only_for_a_wingman_near_a_zone():
    """reward.slot_zone_gate (session 38): wingman 2 flies 300 m from a 200 m zone's centre
    (inside 2 R_O), wingman 1 and the leader 1.3 km from it: only wingman 2 loses its pull."""
    near = dict(TWO, obstacles=[{"x": 5000.0, "y": 2700.0, "radius": 200.0}])
    gated, plain = (make_env(wingmen=2, obstacles=1, observation="plus", reward="masac-ca+",
                             overrides=[f"reward.slot_zone_gate={v}"]) for v in ("true", "false"))
    gated.reset(scenario=near)
    plain.reset(scenario=near)
    actions = np.zeros((1, 3, 2))
    a, b = gated.step(actions), plain.step(actions)
    assert not a.terminated.any() and np.count_nonzero(a.terms[..., NOT_FOLLOW] - b.terms[..., NOT_FOLLOW]) == 0
    diff = a.terms[0, :, FOLLOW] - b.terms[0, :, FOLLOW]
    slot_dist = np.hypot(*(plain.pos[0, :1] + plain.slot_offset - plain.pos[0, 1:]).T)
    assert diff[0] == 0.0 and diff[1] == 0.0
    np.testing.assert_allclose(diff[2], Config().reward.slot_shaping * slot_dist[1], rtol=1e-9)
    # with no zone in play nothing is gated
    free = [make_env(wingmen=2, obstacles=0, observation="plus", reward="masac-ca+", overrides=[f"reward.slot_zone_gate={v}"])
            for v in ("true", "false")]
    for env in free:
        env.reset(scenario=TWO)
    np.testing.assert_array_equal(free[0].step(actions).terms, free[1].step(actions).terms)


@pytest.mark.parametrize("layout,width", [("plus", 16), ("relative-plus", 16), (PLAN_PLUS, 20)])
def test_plus_parallel_api_test(layout, width):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(parallel_env(wingmen=2, observation=layout, reward="masac-ca+"), num_cycles=200)
    env = parallel_env(wingmen=2, observation=layout)
    assert env.observation_space("wingman_1").shape == (width,)


def test_plus_trains_evaluates_with_more_wingmen_and_exports(tmp_path):
    run = tmp_path / "plus"
    sets = [x for s in SMALL for x in ("--set", s)]
    result = runner.invoke(app, ["train", "--algo", "masac-ca+", "--wingmen", "2", "--episodes", "3", "--run", str(run), *sets,
                                 "--set", "env.observation=relative-tgo"])  # the defaults before session 42
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["eval", "--run", str(run), "--episodes", "4", "--obstacles", "1", "--wingmen", "1..4", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)
    assert [r["wingmen"] for r in rows] == [1, 2, 3, 4] and all(r["episodes"] == 4 for r in rows)
    out = tmp_path / "onnx"
    result = runner.invoke(app, ["export", "--run", str(run), "--format", "onnx", "--out", str(out)])
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "policy.json").read_text())
    assert manifest["input"]["shape"] == ["batch", 16]
    assert manifest["observation"]["layout"] == "relative-plus"  # masac-ca+ on "relative-tgo"
    assert manifest["observation"]["wingman"][-6:] == list(WINGMAN_RELATIVE_PLUS)
    obs = np.random.default_rng(1).uniform(-1, 1, (8, 16)).astype(np.float32)
    assert run_exported("onnx", out / "wingman.onnx", obs).shape == (8, 2)
