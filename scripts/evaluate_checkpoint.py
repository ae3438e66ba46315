"""Deterministic Monte Carlo evaluation of a run's checkpoint (interim, until `swarmctl eval`).

    python scripts/evaluate_checkpoint.py RUN_DIR [--dt 0.1] [--episodes 100] [--seed 12345] [--which latest|best] [--live]
                                                  [--wingmen K] [--obstacles M]

Builds the run's env at the given dt (and with K wingmen, M zones when given), steps
`episodes` fresh episodes of its scenario in one batch with the deterministic policy (tanh of
the actor's mean) and prints MSR, the outcome mix (`wingmen_late` includes episodes in which
a wingman was lost: `wingman_lost_episodes`), the Table 3 means and `wingman_failures` as one
JSON line. `wingman_failures` counts, over every wingman of every episode in which the leader
arrived, why that wingman broke success: `early` (it arrived T_max or more before the leader),
`late` (it arrived T_max or more after), `missed` (alive but outside the goal circle when the
window closed; `missed_goal_distance_m` their median distance to the goal centre), `lost` (hit
a zone or left the plane); `of` = the wingmen counted.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmctl.env import OUTCOMES, EpisodeRecords, SwarmEnv
from swarmctl.policy import load_policy
from swarmctl.training import torch_threads


def wingman_failures(arrive_step: np.ndarray, alive: np.ndarray, goal_dist: np.ndarray, window_steps: float) -> dict:
    """Why wingmen broke success, over the episodes whose leader arrived. arrive_step (n, N)
    step of arrival or -1, alive (n, N) bool, goal_dist (n, N) m to the goal centre, all at the
    end of each episode; window_steps T_max / dt."""
    led = arrive_step[:, 0] >= 0
    a, lead, ok = arrive_step[led, 1:], arrive_step[led, :1], alive[led, 1:]
    arrived = a >= 0
    missed = ok & ~arrived
    return {
        "early": int((arrived & (lead - a >= window_steps)).sum()),
        "late": int((arrived & (a - lead >= window_steps)).sum()),
        "missed": int(missed.sum()),
        "missed_goal_distance_m": round(float(np.median(goal_dist[led, 1:][missed])), 1) if missed.any() else None,
        "lost": int((~ok).sum()),
        "of": int(a.size),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--which", default="latest", choices=("latest", "best"))
    ap.add_argument("--live", action="store_true", help="fly the live actor, not the averaged one (sac.policy_avg_tau > 0)")
    ap.add_argument("--wingmen", type=int, default=None, help="wingmen per episode (default: the run's)")
    ap.add_argument("--obstacles", type=int, default=None, help="zones per episode (default: the run's)")
    args = ap.parse_args()
    torch_threads()
    policy = load_policy(args.run, args.which, averaged=not args.live)
    cfg, learner = policy.cfg, policy.learner
    env_cfg = replace(cfg.env, dt=args.dt)
    if args.wingmen is not None:
        env_cfg = replace(env_cfg, wingmen=args.wingmen)
    if args.obstacles is not None:
        env_cfg = replace(env_cfg, obstacles=args.obstacles, obstacles_max=0)
    env = SwarmEnv(env_cfg, cfg.reward, n_envs=args.episodes, seed=args.seed, auto_reset=False)
    obs, records = env.reset(), []
    rng = np.random.default_rng(args.seed)
    final = np.zeros(args.episodes, dtype=bool)
    arrive_step, alive, goal_dist = env.arrive_step.copy(), env.alive.copy(), np.zeros(env.alive.shape)
    while not env.done.all():
        act = learner.act(obs, deterministic=True) if learner is not None else rng.uniform(-1, 1, obs.shape[:-1] + (2,))
        res = env.step(act)
        obs = res.next_obs
        if res.episodes is not None:
            records.append(res.episodes)
        now = env.done & ~final  # the state each episode ended in
        arrive_step[now], alive[now] = env.arrive_step[now], env.alive[now]
        goal_dist[now] = np.linalg.norm(env.pos[now] - env.goal[now][:, None], axis=-1)
        final |= now
    rec = EpisodeRecords.concat(records)
    out = {
        "run": str(args.run), "checkpoint": args.which, "live": args.live, "episodes_trained": policy.episodes_trained,
        "dt": args.dt, "episodes": len(rec), "seed": args.seed, "msr": float(rec.success.mean()),
        "outcomes": dict(zip(OUTCOMES, np.bincount(rec.outcome, minlength=len(OUTCOMES)).tolist())),
        "wingman_lost_episodes": int((rec.wingmen_lost > 0).sum()),  # a wingman hit a zone or left the plane
        "fkr": float(rec.fkr.mean()), "fkr_leader_distance": float(rec.fkr_leader_distance.mean()),
        "duration": float(rec.steps.mean()), "path_length": float(rec.path_length.mean()),
        "energy": float(rec.energy.mean()), "collisions": int(rec.collisions.sum()), "abruptness": float(rec.abruptness.mean()),
        "wingman_failures": wingman_failures(arrive_step, alive, goal_dist, env.window_steps),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
