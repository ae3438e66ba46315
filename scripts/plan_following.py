"""How a planner run's wingmen follow the planner's heading, early and not (docs/learning.md,
session 41).

    python scripts/plan_following.py runs/reference/masac-ca+-plan [RUN ...] [--wingmen 3]
        [--episodes 100] [--seed 2026] [--set env.plan_saturate=true]

Flies each run's deterministic policy (dt 0.1, one zone) and, over every step of every
wingman still flying, splits the steps into "early" (its t_go gap column, observation column
11, above 0.05: it would arrive before the leader) and the others. For each part it prints
one JSON line per run: `steps`, `off_ahead` (the fraction of them where the planned heading
lies more than 20 degrees off but ahead, plan_cos > 0), `toward_plan` (the mean turn command,
in units of the turn-rate limit, times the sign of the plan's side there: +1 is a full turn
toward the plan, -1 away) and `accel` (the mean speed command, units of the acceleration
limit). Runs without the planner's columns (`env.observation` not in PLAN_LAYOUTS) are refused
with one line, exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from swarmctl.env import SwarmEnv
from swarmctl.env.observations import PLAN_LAYOUTS
from swarmctl.errors import SwarmctlError
from swarmctl.policy import flown_with, load_policy
from swarmctl.sweep import cell_env
from swarmctl.training import torch_threads

TGO_GAP, PLAN_COS, PLAN_SIN = 11, 12, 13  # observation columns (swarmctl.env.observations)
EARLY_GAP = 0.05  # t_go gap column above which a wingman counts as early
OFF_DEG = 20.0  # a plan this far off ahead asks for a turn


def follow(run: Path, *, wingmen: int, episodes: int, seed: int, sets: list[str]) -> dict:
    """{"run", "early": {...}, "not_early": {...}} for `run` (see the module docstring)."""
    pol = load_policy(run)
    if sets:
        pol = flown_with(pol, sets)
    if pol.cfg.env.observation not in PLAN_LAYOUTS:
        raise SwarmctlError(f"{run}: observation {pol.cfg.env.observation!r} has no planner columns")
    act = pol.actor_fn()
    env = SwarmEnv(cell_env(pol, wingmen, 1, dt=0.1, scenario=None, perturb_goal=False), pol.cfg.reward, n_envs=episodes,
                   seed=seed, auto_reset=False)
    obs, parts = env.reset(), []
    while not env.done.all():
        a = act(obs)
        flying = (~env.done)[:, None] & env.alive[:, 1:] & ~env.arrived[:, 1:]  # (n, K)
        o = obs[:, 1:][flying]  # (steps, D)
        parts.append(np.stack([o[:, TGO_GAP], o[:, PLAN_COS], o[:, PLAN_SIN], a[:, 1:, 1][flying], a[:, 1:, 0][flying]], -1))
        obs = env.step(a).next_obs
    gap, c, s, turn, accel = np.concatenate(parts).T
    angle = np.degrees(np.arctan2(s, c))
    off = (c > 0) & (np.abs(angle) > OFF_DEG)
    out = {"run": str(run), "wingmen": wingmen, "episodes": episodes, "seed": seed}
    for name, part in (("early", gap > EARLY_GAP), ("not_early", gap <= EARLY_GAP)):
        here = part & off
        out[name] = {"steps": int(part.sum()), "off_ahead": float(here.sum() / max(part.sum(), 1)),
                     "toward_plan": float(np.mean(turn[here] * np.sign(s[here]))) if here.any() else float("nan"),
                     "accel": float(accel[part].mean()) if part.any() else float("nan")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--wingmen", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="env.key=value")
    args = ap.parse_args()
    torch_threads()
    try:
        if args.wingmen < 1 or args.episodes < 1:
            raise SwarmctlError("--wingmen and --episodes must be >= 1")
        for run in args.runs:
            print(json.dumps(follow(run, wingmen=args.wingmen, episodes=args.episodes, seed=args.seed, sets=args.sets)))
    except SwarmctlError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
