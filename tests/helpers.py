"""Small builders shared by the tests."""

from __future__ import annotations

import copy
import math
import os
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from swarmctl.config import Config
from swarmctl.env import SwarmEnv
from swarmctl.env.observations import obs_dim

D = obs_dim(Config().env.observation)  # values per UAV observation with the defaults (12, "relative-tgo")

LINE = {
    "leader": {"x": 5000.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
    "wingmen": [{"x": 4700.0, "y": 4000.0, "heading": 0.0, "speed": 150.0}],
    "goal": {"x": 8000.0, "y": 4000.0},
    "obstacles": [{"x": 6500.0, "y": 4000.0, "radius": 200.0}],
}


def scenario(**changes):
    """A deep copy of the issue's example placement with top-level entries replaced."""
    out = copy.deepcopy(LINE)
    out.update(copy.deepcopy(changes))
    return out


def make_env(n_envs=1, seed=0, auto_reset=True, overrides=(), **env_changes) -> SwarmEnv:
    """A SwarmEnv on the default config with EnvConfig fields replaced."""
    from swarmctl.config import load_config

    cfg = load_config(None, list(overrides)) if overrides else Config()
    return SwarmEnv(replace(cfg.env, **env_changes), cfg.reward, n_envs=n_envs, seed=seed, auto_reset=auto_reset)


def hand_wrap(a: float) -> float:
    """(-pi, pi] by repeated +-2 pi, independent of the library's formula."""
    while a > math.pi:
        a -= 2.0 * math.pi
    while a <= -math.pi:
        a += 2.0 * math.pi
    return a


def run_all(argvs: list[list[str]], timeout: float = 120.0) -> list[subprocess.CompletedProcess]:
    """Run the commands, as many at a time as this process may use cores (each a fresh
    interpreter that imports torch for a few seconds, with one torch thread), and return their
    CompletedProcess in order, stdout and stderr as text."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = lambda argv: subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)  # noqa: E731
    with ThreadPoolExecutor(max_workers=len(os.sched_getaffinity(0))) as pool:
        return list(pool.map(run, argvs))
