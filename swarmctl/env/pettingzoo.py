"""PettingZoo `ParallelEnv` adapter over one sub-environment of the batched core.

    env = swarmctl.env.parallel_env(wingmen=2, dt=0.1)
    obs, infos = env.reset(seed=0, options={"scenario": {...}})
    obs, rewards, terminations, truncations, infos = env.step({a: env.action_space(a).sample() ...})

Agents are `leader`, `wingman_1` ... `wingman_K`. A wingman that is destroyed or leaves the
plane is terminated and leaves `agents`; a UAV holding at the goal stays until the episode
ends, and its actions are ignored. `infos[agent]` holds the UAV's state after the step in SI
units (`x`, `y` m, `heading` rad, `speed` m/s), `arrived`, `alive`, and after a step the
unweighted `reward_terms` of its role.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarmctl.config import TERMS, Config
from swarmctl.env.core import SwarmEnv
from swarmctl.env.observations import OBS_BOUND
from swarmctl.errors import ActionError, ConfigError

LEADER_TERMS = tuple(t for t in TERMS if t != "dtgo")
WINGMAN_TERMS = tuple(t for t in TERMS if t != "termination")


class SwarmParallelEnv(ParallelEnv):
    """One episode at a time of 1 leader + `wingmen` wingmen.

    config: a full Config (defaults if None); overrides: EnvConfig fields (dt, obstacles,
    scenario, reward, ...) applied on top. Training defaults (dt = 1 s) unless overridden.
    """

    metadata = {"name": "swarmctl_v0", "render_modes": []}

    def __init__(self, wingmen: int = 1, config: Config | None = None, **overrides: Any):
        config = config if config is not None else Config()
        try:
            env_cfg = replace(config.env, wingmen=wingmen, **overrides)
        except TypeError as err:
            raise ConfigError("env", f"unknown override: {err}") from None
        self.config = replace(config, env=env_cfg)
        self.core = SwarmEnv(env_cfg, self.config.reward, n_envs=1, auto_reset=False)
        self.possible_agents = ["leader"] + [f"wingman_{k}" for k in range(1, wingmen + 1)]
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.render_mode = None
        self.state_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (self.core.obs_dim * len(self.possible_agents),), np.float32)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        """Box(-1.5, 1.5, (D,), float32): the paper's normalised 10-vector (D = 16 with the "plus" observation)."""
        return spaces.Box(-OBS_BOUND, OBS_BOUND, (self.core.obs_dim,), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        """Box(-1, 1, (2,), float32): (acceleration, turn rate) as fractions of the role's limits."""
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _info(self, i: int) -> dict[str, Any]:
        c = self.core
        return {
            "x": float(c.pos[0, i, 0]),
            "y": float(c.pos[0, i, 1]),
            "heading": float(c.heading[0, i]),
            "speed": float(c.speed[0, i]),
            "arrived": bool(c.arrived[0, i]),
            "alive": bool(c.alive[0, i]),
        }

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """New episode; options={"scenario": S} places every object exactly (SI units)."""
        scenario = (options or {}).get("scenario")
        obs = self.core.reset(seed=seed, scenario=scenario)
        self.agents = list(self.possible_agents)
        return (
            {a: obs[0, i] for i, a in enumerate(self.agents)},
            {a: self._info(i) for i, a in enumerate(self.agents)},
        )

    def step(self, actions: dict[str, Any]):
        """Apply each live agent's action (2,) in [-1, 1]; missing agents hold still (0, 0)."""
        if not self.agents:
            raise RuntimeError("episode is over: call reset()")
        batch = np.zeros((1, len(self.possible_agents), 2))
        for agent, act in actions.items():
            if agent not in self._index:
                raise ActionError(f"unknown agent {agent!r}")
            act = np.asarray(act, dtype=np.float64)
            if act.shape != (2,):
                raise ActionError(f"action of {agent} must have shape (2,), got {act.shape}")
            batch[0, self._index[agent]] = act
        res = self.core.step(batch)
        live = self.agents
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in live:
            i = self._index[agent]
            names = LEADER_TERMS if i == 0 else WINGMAN_TERMS
            obs[agent] = res.next_obs[0, i]
            rewards[agent] = float(res.reward[0, i])
            terms[agent] = bool(res.terminated[0, i])
            truncs[agent] = bool(res.truncated[0]) and not terms[agent]
            info = self._info(i)
            info["reward_terms"] = {name: float(res.terms[0, i, TERMS.index(name)]) for name in names}
            if res.episodes is not None:
                info["episode"] = {field: np.asarray(value)[0].tolist() for field, value in res.episodes._asdict().items()}
            infos[agent] = info
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """Global state (D N,) float32 (D = obs_dim): every UAV's observation concatenated."""
        return self.core.state()[0]

    def render(self) -> None:
        """No rendering (render_mode is None)."""
        return None

    def close(self) -> None:
        """Nothing to release."""
        return None
