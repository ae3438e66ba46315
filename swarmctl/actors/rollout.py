"""The rollout routine: a batched env driven by a policy, one transition per sub-env per step.

The same `Rollout` serves in-process training, Ray workers (later) and evaluation. A policy
is any callable `obs (n, N, D) float32 (D = env.obs_dim, 12 by default) -> actions (n, N, 2) in [-1, 1]`.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from swarmctl.env import EpisodeRecords, SwarmEnv
from swarmctl.learner.noise import OUNoise

Policy = Callable[[np.ndarray], np.ndarray]


class Transitions(NamedTuple):
    """n transitions of an N-UAV swarm (a rollout step, or a replay sample).

    obs, next_obs (n, N, D) float32; action (n, N, 2) float32 in [-1, 1] as applied (noise
    included); reward (n, N) float32; terminated (n, N) bool (no bootstrap for that UAV);
    truncated (n,) bool (time limit); valid (n, N) bool (the UAV took part in the step).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    valid: np.ndarray


class StepBatch(NamedTuple):
    """One env step of n sub-environments: its transitions and the episodes that ended (or None)."""

    transitions: Transitions
    episodes: EpisodeRecords | None


class RandomPolicy:
    """Uniform actions in [-1, 1]^2 from a numpy Generator (the paper's random strategy)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, obs.shape[:-1] + (2,)).astype(np.float32)


class Rollout:
    """Steps `env` (built with auto_reset=False) and restarts finished episodes itself, so the
    caller can act between an episode's end and the next one's start (checkpoints).

    noise: optional OU process added to the actions while `explore` is set.
    """

    def __init__(self, env: SwarmEnv, *, noise: OUNoise | None = None):
        if env.auto_reset:
            raise ValueError("Rollout needs an env built with auto_reset=False")
        self.env, self.noise = env, noise
        self.obs = env.obs

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start every sub-environment afresh; returns obs (n, N, D)."""
        self.obs = self.env.reset(seed=seed)
        if self.noise is not None:
            self.noise.reset()
        return self.obs

    def step(self, policy: Policy, *, explore: bool = False) -> StepBatch:
        """Act with `policy` (plus OU noise if `explore`), step the env, return the transitions."""
        action = np.asarray(policy(self.obs), dtype=np.float32)
        if explore and self.noise is not None:
            action = np.clip(action + self.noise(), -1.0, 1.0).astype(np.float32)
        res = self.env.step(action)
        batch = StepBatch(
            Transitions(self.obs, action, res.reward.astype(np.float32), res.next_obs, res.terminated, res.truncated, res.valid),
            res.episodes,
        )
        self.obs = res.next_obs
        return batch

    def restart_finished(self) -> np.ndarray:
        """Reset the sub-environments whose episode ended (and their noise); returns obs."""
        done = self.env.done.copy()
        if done.any():
            self.obs = self.env.reset_done()
            if self.noise is not None:
                self.noise.reset(done)
        return self.obs
