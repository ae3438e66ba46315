"""n-step targets (`sac.n_step`): chains through the replay ring, checked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from swarmctl.actors.rollout import RandomPolicy, Rollout
from swarmctl.config import Config
from swarmctl.env import SwarmEnv
from swarmctl.env.observations import obs_dim
from swarmctl.learner.replay import Replay

GAMMA = 0.9


def _episode_rows(stream: int, length: int, *, terminal: bool = True) -> list[tuple]:
    """Rows of one 2-UAV episode of `length` steps: obs_t = (stream, t, ...), reward_t = (t + 1, 10 (t + 1))."""
    rows = []
    for t in range(length):
        obs = np.full((2, 10), 0.0, np.float32)
        obs[:, 0], obs[:, 1] = stream, t
        nxt = obs.copy()
        nxt[:, 1] = t + 1
        last = t == length - 1
        term = np.array([last and terminal] * 2)
        rows.append((obs, np.zeros((2, 2), np.float32), np.array([t + 1, 10 * (t + 1)], np.float32), nxt, term,
                     np.bool_(last and not terminal), np.ones(2, bool)))
    return rows


def _add(rep: Replay, rows: list[tuple]) -> None:
    for r in rows:
        rep.add(*(np.asarray(x)[None] for x in r))


def _chain(rep: Replay, row: int, n: int, window: int = 1):
    from swarmctl.learner.nstep import follow_chains

    return follow_chains(rep.data, position=rep.position, size=rep.size, idx=np.array([row]), n=n, gamma=GAMMA, window=window)


def test_chain_sums_discounted_rewards_and_bootstraps_from_the_last_step():
    rep = Replay(capacity=50, n_uavs=2)
    _add(rep, _episode_rows(0, 6) + _episode_rows(1, 4))
    s, disc = _chain(rep, 1, n=3)  # steps 1, 2, 3 of the first episode
    assert s.reward[0] == pytest.approx([2 + GAMMA * 3 + GAMMA**2 * 4, 10 * (2 + GAMMA * 3 + GAMMA**2 * 4)], rel=1e-6)
    assert disc[0] == pytest.approx(GAMMA**3)
    assert s.next_obs[0, 0, 1] == 4 and not s.terminated[0].any()
    assert s.obs[0, 0, 1] == 1  # the sampled row's own observation and action stay


def test_chain_stops_at_the_end_of_an_episode_and_at_the_newest_row():
    rep = Replay(capacity=50, n_uavs=2)
    _add(rep, _episode_rows(0, 6) + _episode_rows(1, 4, terminal=False))
    s, disc = _chain(rep, 4, n=5)  # steps 4, 5; step 5 ends the episode (terminated)
    assert s.reward[0, 0] == pytest.approx(5 + GAMMA * 6) and disc[0] == pytest.approx(GAMMA**2)
    assert s.terminated[0].all()
    s, disc = _chain(rep, 8, n=5)  # steps 2, 3 of the second episode, truncated at 3: no further rows
    assert s.reward[0, 0] == pytest.approx(3 + GAMMA * 4) and disc[0] == pytest.approx(GAMMA**2)
    assert s.truncated[0] and not s.terminated[0].any()


def test_chain_finds_its_stream_among_interleaved_ones_and_across_the_ring_wrap():
    a, b = _episode_rows(0, 8), _episode_rows(1, 8)
    rows = [r for pair in zip(a, b) for r in pair]  # two streams, alternating
    rep = Replay(capacity=12, n_uavs=2)  # 16 rows: the ring wraps, rows 0-3 (steps 0-1) overwritten
    _add(rep, rows)
    row = int(np.flatnonzero((rep.data["obs"][:, 0, 0] == 1) & (rep.data["obs"][:, 0, 1] == 4))[0])  # stream 1, step 4
    s, disc = _chain(rep, row, n=3, window=2)
    assert s.reward[0, 0] == pytest.approx(5 + GAMMA * 6 + GAMMA**2 * 7) and disc[0] == pytest.approx(GAMMA**3)
    assert s.next_obs[0, 0, 0] == 1 and s.next_obs[0, 0, 1] == 7
    s, disc = _chain(rep, row, n=3, window=1)  # a window too small finds no successor: one step
    assert s.reward[0, 0] == pytest.approx(5) and disc[0] == pytest.approx(GAMMA)


def test_n_step_1_is_the_one_step_sample():
    cfg = Config()
    env = SwarmEnv(cfg.env, cfg.reward, n_envs=2, seed=3, auto_reset=False)
    rollout, policy = Rollout(env), RandomPolicy(np.random.default_rng(0))
    rollout.reset()
    rep = Replay(capacity=300, n_uavs=2, obs_dim=obs_dim(cfg.env.observation))
    for _ in range(200):
        rollout.restart_finished()
        rep.add(*rollout.step(policy).transitions)
    one = rep.sample(64, np.random.default_rng(5))
    same, disc = rep.sample_n_step(64, np.random.default_rng(5), n=1, gamma=GAMMA, window=2)
    assert all(np.array_equal(x, y) for x, y in zip(one, same))
    assert np.allclose(disc, GAMMA)
    longer, disc = rep.sample_n_step(64, np.random.default_rng(5), n=4, gamma=GAMMA, window=2)
    assert np.array_equal(longer.obs, one.obs) and (disc < GAMMA).mean() > 0.8  # real env: chains found



def _critic(learner) -> list:
    net = learner.qf if hasattr(learner, "qf") else learner.critic
    return [p.detach().clone() for p in net.parameters()]


def test_sac_and_maddpg_bootstrap_with_the_per_row_discount():
    """A discount of gamma everywhere is the one-step update, bit for bit; gamma^3 is not."""
    import copy

    import torch

    from swarmctl.learner.maddpg import MaddpgLearner
    from tests.test_sac_update import tiny_batch, tiny_learner

    batch = tiny_batch(1)
    for make in (tiny_learner, lambda: MaddpgLearner(n_uavs=2, cfg=tiny_learner().cfg, seed=3)):
        base = make()
        same, deeper = copy.deepcopy(base), copy.deepcopy(base)
        base.update(batch)
        same.update(batch._replace(discount=torch.full_like(batch.reward, base.cfg.gamma)))
        deeper.update(batch._replace(discount=torch.full_like(batch.reward, base.cfg.gamma**3)))
        assert all(torch.equal(p, q) for p, q in zip(_critic(base), _critic(same)))
        assert not all(torch.equal(p, q) for p, q in zip(_critic(base), _critic(deeper)))
