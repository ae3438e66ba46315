"""What a policy's wingman does with its timing (docs/learning.md, session 22).

    python scripts/tgo_study.py RUN [RUN ...] [--checkpoint ep200] [--episodes 100] [--seed 4242] [--dt 1]

Flies each run's policy (deterministic, the averaged actor as `swarmctl eval`) on `--episodes`
episodes (one batch) at `--dt` (default the training dt, 1 s) and prints one JSON line per run:
the success rate, the wingmen that arrive more than the arrival window (T_max) before or after
the leader (`early`, `late`, counts of episodes), how
often the wingman arrives, the median speeds of leader and wingman (m/s) while both fly, and
the share of the wingman's flying steps whose t_go gap |t_go,wingman - t_go,leader| (Eq. 16)
lies beyond the reward's cap `reward.tgo_cap`, where the dtgo penalty is flat, the share of
them flown away from the goal (heading error beyond 90 degrees), and the wingman's median
distance to the goal (m) when the leader arrives (the wingman's own arrival step: 0). A snapshot
(`--checkpoint epN`) needs a run trained with `--set train.snapshot_every=...`.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmctl.env import EpisodeRecords
from swarmctl.env.core import SwarmEnv
from swarmctl.env.geometry import norm2, time_to_go
from swarmctl.policy import load_policy
from swarmctl.training import torch_threads


def study(run: Path, checkpoint: str, episodes: int, seed: int, dt: float = 1.0) -> dict:
    """The timing figures of one run's policy (see the module docstring)."""
    pol = load_policy(run, checkpoint)
    rc = pol.cfg.reward
    env = SwarmEnv(replace(pol.cfg.env, dt=dt), rc, n_envs=episodes, seed=seed, auto_reset=False)
    arrive = np.full((episodes, 2), -1)  # arrival step of the leader and the wingman
    obs, act, parts = env.reset(), pol.actor_fn(), []
    speeds, beyond, away, flying_steps, step = [], 0, 0, 0, 0
    at_leader_arrival = np.full(episodes, np.nan)  # the wingman's distance to the goal then, m
    while not env.done.all():
        to_goal = env.goal[:, None, :] - env.pos  # (n, N, 2) m
        err = env.heading - np.arctan2(to_goal[..., 1], to_goal[..., 0])
        tgo = time_to_go(norm2(to_goal), env.speed, err, env.arrived, rc.tgo_speed_floor)  # (n, N) s
        flying = ~env.done & env.alive[:, 1] & ~env.arrived[:, 1] & ~env.arrived[:, 0]  # (n,) both still flying
        beyond += int((np.abs(tgo[:, 1] - tgo[:, 0]) > rc.tgo_cap)[flying].sum())
        flying_steps += int(flying.sum())
        away += int((np.cos(err[:, 1]) < 0.0)[flying].sum())
        speeds.append(env.speed[flying])
        was_arrived = env.arrived[:, 0].copy()
        res = env.step(act(obs))
        now = env.arrived[:, 0] & ~was_arrived
        at_leader_arrival[now] = norm2(env.goal - env.pos[:, 1])[now]
        step += 1
        arrive[env.arrived[:, :2] & (arrive < 0)] = step
        obs = res.next_obs
        if res.episodes is not None:
            parts.append(res.episodes)
    rec = EpisodeRecords.concat(parts)
    v = np.concatenate(speeds)  # (steps, N) m/s
    both = (arrive >= 0).all(axis=1)
    gap = (arrive[both, 1] - arrive[both, 0]) * dt  # s, < 0: the wingman first
    window = pol.cfg.env.arrival_window
    return {"run": str(run), "checkpoint": checkpoint, "dt": dt, "tgo_cap": rc.tgo_cap, "success": float(rec.success.mean()),
            "early": int((gap <= -window).sum()), "late": int((gap >= window).sum()),
            "wingman_arrived": float((rec.wingmen_arrived > 0).mean()),
            "leader_speed_median": float(np.median(v[:, 0])), "wingman_speed_median": float(np.median(v[:, 1])),
            "wingman_at_min_speed": float(np.mean(v[:, 1] <= pol.cfg.env.wingman.speed_min + 1.0)),
            "gap_beyond_cap": beyond / max(flying_steps, 1), "wingman_heading_away": away / max(flying_steps, 1),
            "wingman_goal_distance_at_leader_arrival_median": float(np.nanmedian(at_leader_arrival))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--checkpoint", default="latest")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--dt", type=float, default=1.0)
    a = ap.parse_args()
    torch_threads()
    for run in a.runs:
        print(json.dumps(study(run, a.checkpoint, a.episodes, a.seed, a.dt)), flush=True)


if __name__ == "__main__":
    main()
