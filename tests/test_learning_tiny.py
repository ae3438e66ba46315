"""A tiny learning test: in a few hundred steps SAC learns to steer both roles toward the goal.

Only the goal term (-C2 |phi| per step) is switched on, both UAVs start 1.2 rad off the
bearing to the goal, and episodes last 12 steps. Untrained, the deterministic policy keeps
its heading error near 1.2-1.7 rad; after 400 env steps (and updates) it must be below 0.7
rad for both roles, and at most half of where it started.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmctl.actors.rollout import Rollout
from swarmctl.config import TERMS, load_config
from swarmctl.env import SwarmEnv
from swarmctl.learner.batch import role_batch
from swarmctl.learner.replay import Replay
from swarmctl.learner.sac import SacLearner

OFF = [f"reward.{role}.weights.{t}=0" for role in ("leader", "wingman") for t in TERMS if t != "goal"]
CFG = load_config(None, ["sac.hidden=[64, 64]", "env.observation=relative", "env.max_steps=12", "reward.leader.weights.goal=0.1", "reward.wingman.weights.goal=0.1", *OFF])
SCENARIO = {
    "leader": {"x": 5000.0, "y": 2000.0, "heading": np.pi / 2 + 1.2, "speed": 150.0},
    "wingmen": [{"x": 5300.0, "y": 2000.0, "heading": np.pi / 2 - 1.2, "speed": 150.0}],
    "goal": {"x": 5000.0, "y": 6000.0},
    "obstacles": [],
}


def final_heading_error(learner) -> np.ndarray:
    """Mean |phi| (rad) per role over the last 4 steps of a deterministic episode."""
    env = SwarmEnv(CFG.env, CFG.reward, n_envs=1, auto_reset=False)
    obs = env.reset(scenario=SCENARIO)
    errors = []
    while not env.done[0]:
        res = env.step(learner.act(obs, deterministic=True))
        obs = res.next_obs
        errors.append(np.abs(res.terms[0, :, TERMS.index("goal")]) / np.array([10.0, 5.0]))  # / C2
    return np.mean(errors[-4:], axis=0)


@pytest.mark.parametrize("seed", [0])
def test_sac_learns_to_steer_at_the_goal(seed):
    env = SwarmEnv(CFG.env, CFG.reward, n_envs=1, seed=seed, auto_reset=False)
    env.reset(scenario=SCENARIO)
    rollout = Rollout(env)
    learner = SacLearner(n_uavs=2, cfg=CFG.sac, seed=seed)
    replay = Replay(capacity=5000, n_uavs=2)
    rng = np.random.default_rng(seed)
    before = final_heading_error(learner)
    for _ in range(400):
        rollout.restart_finished()
        b = rollout.step(learner.act)
        replay.add(*b.transitions)
        if len(replay) >= 64:
            learner.update(role_batch(replay.sample(64, rng), rng))
    after = final_heading_error(learner)
    assert (before > 1.0).all(), before
    assert (after < 0.7).all() and (after <= before / 2).all(), (before, after)
