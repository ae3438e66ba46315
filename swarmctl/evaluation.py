"""Monte Carlo evaluation: fresh episodes stepped as one batch with a deterministic policy.

    records = evaluate(act, cfg.env, cfg.reward, episodes=100, seed=12345)

Episodes are split into fixed chunks of `CHUNK` episodes, each with its own seed drawn
from `seed`, so the result is the same whether the chunks run here or on any number of Ray
workers (`WorkerPool.evaluate`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from swarmctl.config import EnvConfig, RewardConfig
from swarmctl.env import EpisodeRecords, SwarmEnv

CHUNK = 50  # episodes per batch (and per worker task)


def chunk_plan(episodes: int, seed: int) -> list[tuple[int, int]]:
    """[(n_episodes, seed)] of the chunks that make up an evaluation of `episodes` episodes."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    sizes = [CHUNK] * (episodes // CHUNK) + ([episodes % CHUNK] if episodes % CHUNK else [])
    seeds = np.random.SeedSequence([seed, 11]).generate_state(len(sizes), np.uint32)
    return [(n, int(s)) for n, s in zip(sizes, seeds)]


Act = Callable[[np.ndarray], np.ndarray]


def run_chunk(act: Act | None, env_cfg: EnvConfig, reward_cfg: RewardConfig, n: int, seed: int) -> EpisodeRecords:
    """`n` episodes from fresh starts drawn with `seed`, stepped together until all ended.

    act: obs (n, N, 10) float32 -> actions (n, N, 2) in [-1, 1]; None for the random policy
    (uniform actions seeded by `seed`). Records come in env order.
    """
    if act is None:
        from swarmctl.actors.rollout import RandomPolicy

        act = RandomPolicy(np.random.default_rng(seed))
    env = SwarmEnv(env_cfg, reward_cfg, n_envs=n, seed=seed, auto_reset=False)
    obs, parts = env.reset(), []
    while not env.done.all():
        res = env.step(act(obs))
        obs = res.next_obs
        if res.episodes is not None:
            parts.append(res.episodes)
    rec = EpisodeRecords.concat(parts)
    order = np.argsort(rec.env, kind="stable")
    return type(rec)(*(np.asarray(field)[order] for field in rec))


def evaluate(act: Act | None, env_cfg: EnvConfig, reward_cfg: RewardConfig, *, episodes: int, seed: int) -> EpisodeRecords:
    """`episodes` evaluation episodes in this process (see `chunk_plan`)."""
    return EpisodeRecords.concat([run_chunk(act, env_cfg, reward_cfg, n, s) for n, s in chunk_plan(episodes, seed)])
