"""Exactly placed swarms for the env tests (`SwarmEnv.reset(scenario=...)`), in metres, rad, m/s."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from swarmctl.config import EnvConfig
from swarmctl.env import SwarmEnv


def uav(x, y, heading=0.0, speed=150.0):
    return {"x": float(x), "y": float(y), "heading": float(heading), "speed": float(speed)}


def scenario(leader, wingmen, goal=(8000.0, 4000.0), obstacles=((1000.0, 1000.0, 200.0),)):
    return {
        "leader": leader,
        "wingmen": list(wingmen),
        "goal": {"x": float(goal[0]), "y": float(goal[1])},
        "obstacles": [{"x": float(x), "y": float(y), "radius": float(r)} for x, y, r in obstacles],
    }


def make_env(wingmen=1, auto_reset=False, **env_overrides) -> SwarmEnv:
    cfg = replace(EnvConfig(), wingmen=wingmen, **env_overrides)
    return SwarmEnv(cfg, n_envs=1, auto_reset=auto_reset)


def act(*pairs):
    """actions (1, N, 2) from one (accel, turn) pair per UAV."""
    return np.array([list(pairs)], dtype=np.float64)


def state_of(env: SwarmEnv, i: int):
    return (env.pos[0, i, 0], env.pos[0, i, 1], env.heading[0, i], env.speed[0, i])
