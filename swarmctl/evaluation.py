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

    act: obs (n, N, D) float32 (D = env.obs_dim) -> actions (n, N, 2) in [-1, 1]; None for the random policy
    (uniform actions seeded by `seed`). Records come in env order.
    """
    return _roll(act, env_cfg, reward_cfg, n, seed, 0)[0]


def trace_first(act: Act | None, env_cfg: EnvConfig, reward_cfg: RewardConfig, *, episodes: int, seed: int, keep: int) -> dict[str, np.ndarray]:
    """The trajectories of the first `keep` episodes of `evaluate(act, ..., episodes, seed)`.

    Returns pos (T+1, k, N, 2) m, heading (T+1, k, N) rad, speed (T+1, k, N) m/s, alive (not lost) and
    arrived (T+1, k, N) bool, goal (T+1, k, 2) m, obstacles (T+1, k, M, 2) m, radius (k, M) m,
    dt (s); row 0 is the start, T the longest of the k episodes (later rows repeat the end).
    """
    n, chunk_seed = chunk_plan(episodes, seed)[0]
    return _roll(act, env_cfg, reward_cfg, n, chunk_seed, min(keep, n))[1]


def _roll(act, env_cfg, reward_cfg, n, seed, keep):
    if act is None:
        from swarmctl.actors.rollout import RandomPolicy

        act = RandomPolicy(np.random.default_rng(seed))
    env = SwarmEnv(env_cfg, reward_cfg, n_envs=n, seed=seed, auto_reset=False)
    obs, parts, frames = env.reset(), [], []

    def snap() -> None:
        frames.append({k: np.array(getattr(env, k)[:keep]) for k in ("pos", "heading", "speed", "alive", "arrived", "goal", "obst_pos")})

    if keep:
        snap()
    while not env.done.all():
        tracing = keep and not env.done[:keep].all()  # a kept episode takes this step
        res = env.step(act(obs))
        obs = res.next_obs
        if res.episodes is not None:
            parts.append(res.episodes)
        if tracing:
            snap()
    rec = EpisodeRecords.concat(parts)
    order = np.argsort(rec.env, kind="stable")
    rec = type(rec)(*(np.asarray(field)[order] for field in rec))
    trace = None
    if keep:
        trace = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
        trace["obstacles"] = trace.pop("obst_pos")
        trace["radius"] = np.array(env.obst_radius[:keep])
        trace["dt"] = np.float64(env_cfg.dt)
    return rec, trace


def evaluate(act: Act | None, env_cfg: EnvConfig, reward_cfg: RewardConfig, *, episodes: int, seed: int) -> EpisodeRecords:
    """`episodes` evaluation episodes in this process (see `chunk_plan`)."""
    return evaluate_traced(act, env_cfg, reward_cfg, episodes=episodes, seed=seed, keep=0)[0]


def evaluate_traced(act: Act | None, env_cfg: EnvConfig, reward_cfg: RewardConfig, *, episodes: int, seed: int,
                    keep: int) -> tuple[EpisodeRecords, dict | None]:
    """`evaluate` plus the trajectories of its first `keep` episodes (see `trace_first`)."""
    parts, trace = [], None
    for i, (n, s) in enumerate(chunk_plan(episodes, seed)):
        rec, tr = _roll(act, env_cfg, reward_cfg, n, s, min(keep, n) if i == 0 else 0)
        parts.append(rec)
        trace = tr if i == 0 else trace
    return EpisodeRecords.concat(parts), trace
