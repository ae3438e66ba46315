"""Session 21's two evaluation studies over trained runs (docs/learning.md, session 21).

    python scripts/eval_study.py hold RUN [RUN ...] [--seed 12345] [--episodes 100]
    python scripts/eval_study.py spread RUN [RUN ...] [--seed 2026] [--episodes 500]
    python scripts/eval_study.py ensemble RUN [RUN ...] [--seed 2026] [--episodes 300] [--combine median]

`hold`: per run, the deterministic MSR at dt 1, at dt 0.1 with the policy acting every step
(the protocol of `swarmctl eval`) and at dt 0.1 with each action held for ten steps (the
policy decides once a second, as in training); one JSON line per run, then the means.
`spread`: every run on the same evaluation episodes at dt 0.1; prints how many episodes
fail in k of the runs, next to what independent failures at the mean rate would give.
`ensemble` (session 24): the runs flown as one policy, every UAV's action each step the
mean or the median over the runs' deterministic actions (each run's averaged actor), on the
same episodes as each run alone; the runs must share one configuration's observation.
All three use the episodes of `swarmctl eval --seed S --episodes N` (swarmctl.evaluation).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmctl.env import EpisodeRecords
from swarmctl.evaluation import chunk_plan, run_chunk
from swarmctl.policy import load_policy
from swarmctl.training import torch_threads


def held(act, k: int):
    """`act` queried every k-th step of a batch stepped in lockstep, its actions held between."""
    state = {"t": 0, "a": None}

    def f(obs: np.ndarray) -> np.ndarray:
        if state["t"] % k == 0:
            state["a"] = act(obs)
        state["t"] += 1
        return state["a"]

    return f


def records(pol, dt: float, seed: int, episodes: int, hold: int = 1, act=None) -> EpisodeRecords:
    """The evaluation episodes of `swarmctl eval` at `dt` in `pol`'s configuration, flown by
    `act` (default: `pol`'s own policy) with actions held for `hold` steps (a fresh hold per
    chunk: each chunk's batch starts at step 0)."""
    env = replace(pol.cfg.env, dt=dt)
    return EpisodeRecords.concat([run_chunk(held(act or pol.actor_fn(), hold), env, pol.cfg.reward, n, s)
                                  for n, s in chunk_plan(episodes, seed)])


def combined(pols, how: str):
    """One policy from several: obs (n, N, D) -> the mean or median over the policies'
    deterministic actions (n, N, 2), taken per UAV and action component."""
    reduce = {"mean": np.mean, "median": np.median}[how]
    return lambda obs: reduce(np.stack([p.act(obs) for p in pols]), axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=("hold", "spread", "ensemble"))
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--episodes", type=int)
    ap.add_argument("--combine", choices=("mean", "median"), default="median", help="ensemble: how the actions are combined")
    a = ap.parse_args()
    torch_threads()
    if a.study == "hold":
        seed, eps, rows = a.seed or 12345, a.episodes or 100, []
        for run in a.runs:
            pol = load_policy(run)
            row = [float(records(pol, dt, seed, eps, k).success.mean()) for dt, k in ((1.0, 1), (0.1, 1), (0.1, 10))]
            rows.append(row)
            print(json.dumps({"run": str(run), "dt1": row[0], "dt0.1": row[1], "dt0.1_held10": row[2]}))
        print(json.dumps({"mean": dict(zip(("dt1", "dt0.1", "dt0.1_held10"), np.mean(rows, axis=0).round(4).tolist()))}))
        return
    if a.study == "ensemble":
        seed, eps = a.seed or 2026, a.episodes or 300
        pols = [load_policy(run) for run in a.runs]
        alone = [float(records(pols[0], 0.1, seed, eps, act=p.actor_fn()).success.mean()) for p in pols]
        together = records(pols[0], 0.1, seed, eps, act=combined(pols, a.combine))
        print(json.dumps({"runs": len(pols), "combine": a.combine, "episodes": eps, "msr_alone": alone,
                          "msr_alone_mean": round(float(np.mean(alone)), 4), "msr_ensemble": float(together.success.mean())}))
        return
    seed, eps = a.seed or 2026, a.episodes or 500
    fails = np.array([~records(load_policy(run), 0.1, seed, eps).success for run in a.runs])  # (runs, episodes)
    p, n = fails.mean(), len(a.runs)
    counts = np.bincount(fails.sum(axis=0), minlength=n + 1)
    from math import comb

    expected = [eps * comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(n + 1)]
    print(json.dumps({"runs": n, "episodes": eps, "mean_msr": round(1 - float(p), 4),
                      "episodes_failing_in_k_runs": counts.tolist(), "independent": [round(e, 1) for e in expected]}))


if __name__ == "__main__":
    main()
