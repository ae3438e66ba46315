"""Deterministic Monte Carlo evaluation of a run's checkpoint (interim, until `swarmctl eval`).

    python scripts/evaluate_checkpoint.py RUN_DIR [--dt 0.1] [--episodes 100] [--seed 12345] [--which latest|best] [--live]

Builds the run's env at the given dt, steps `episodes` fresh episodes of its scenario in one
batch with the deterministic policy (tanh of the actor's mean) and prints MSR, the outcome
mix (`wingmen_late` includes episodes in which a wingman was lost: `wingman_lost_episodes`)
and the Table 3 means as one JSON line.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmctl.env import OUTCOMES, EpisodeRecords, SwarmEnv
from swarmctl.policy import load_policy
from swarmctl.training import torch_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--which", default="latest", choices=("latest", "best"))
    ap.add_argument("--live", action="store_true", help="fly the live actor, not the averaged one (sac.policy_avg_tau > 0)")
    args = ap.parse_args()
    torch_threads()
    policy = load_policy(args.run, args.which, averaged=not args.live)
    cfg, learner = policy.cfg, policy.learner
    env = SwarmEnv(replace(cfg.env, dt=args.dt), cfg.reward, n_envs=args.episodes, seed=args.seed, auto_reset=False)
    obs, records = env.reset(), []
    rng = np.random.default_rng(args.seed)
    while not env.done.all():
        act = learner.act(obs, deterministic=True) if learner is not None else rng.uniform(-1, 1, obs.shape[:-1] + (2,))
        res = env.step(act)
        obs = res.next_obs
        if res.episodes is not None:
            records.append(res.episodes)
    rec = EpisodeRecords.concat(records)
    out = {
        "run": str(args.run), "checkpoint": args.which, "live": args.live, "episodes_trained": policy.episodes_trained,
        "dt": args.dt, "episodes": len(rec), "seed": args.seed, "msr": float(rec.success.mean()),
        "outcomes": dict(zip(OUTCOMES, np.bincount(rec.outcome, minlength=len(OUTCOMES)).tolist())),
        "wingman_lost_episodes": int((rec.wingmen_lost > 0).sum()),  # a wingman hit a zone or left the plane
        "fkr": float(rec.fkr.mean()), "fkr_leader_distance": float(rec.fkr_leader_distance.mean()),
        "duration": float(rec.steps.mean()), "path_length": float(rec.path_length.mean()),
        "energy": float(rec.energy.mean()), "collisions": int(rec.collisions.sum()), "abruptness": float(rec.abruptness.mean()),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
