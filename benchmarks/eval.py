"""Wall time of `swarmctl eval --episodes 100 --obstacles 1..10` against a one-at-a-time loop.

    python benchmarks/eval.py            # readable lines, then the JSON on the last line
    python benchmarks/eval.py --json     # only the JSON object (one line)
    python benchmarks/eval.py --quick    # smoke test: 10 episodes, obstacles 1..2

With 1 and 4 wingmen it times, in the same run,

* batched: `swarmctl.sweep.evaluate_grid` (what `swarmctl eval` runs: every cell's episodes
  stepped as batches of 50, one actor call per step for the whole batch, trajectories of 3
  episodes per cell traced), for `--episodes` episodes at every obstacle count 1..10, dt 0.1;
* loop: the same number of episodes of the same cells, one at a time through the PettingZoo
  adapter (`swarmctl.env.parallel_env`), acting with the same policy on each step's
  observation dict. Its episodes are drawn by the adapter's own seeds, so they are equally
  many and alike in distribution, not the identical layouts.

The policy is a freshly initialised MASAC-CA actor at the default sizes (its quality does
not matter for timing; episodes run until the leader's timeout, crash or arrival).
`--repeats` runs of each, interleaved; medians reported. speedup = loop / batched.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine_info, rounded  # noqa: E402

from swarmctl.config import Config  # noqa: E402
from swarmctl.env import parallel_env  # noqa: E402
from swarmctl.policy import LoadedPolicy  # noqa: E402
from swarmctl.sweep import evaluate_grid, grid  # noqa: E402
from swarmctl.training import make_learner, torch_threads  # noqa: E402


def batched(policy: LoadedPolicy, wingmen: int, obstacles: list[int], episodes: int) -> float:
    t0 = time.perf_counter()
    evaluate_grid(policy, grid([wingmen], obstacles), episodes=episodes, seed=12345, dt=0.1)
    return time.perf_counter() - t0


def loop(policy: LoadedPolicy, wingmen: int, obstacles: list[int], episodes: int) -> float:
    t0 = time.perf_counter()
    for m in obstacles:
        env = parallel_env(wingmen=wingmen, config=policy.cfg, obstacles=m, dt=0.1)
        for e in range(episodes):
            obs, _ = env.reset(seed=10_000 * m + e)
            names = env.possible_agents
            blank = np.zeros(env.observation_space(names[0]).shape, np.float32)  # a gone UAV's row
            while env.agents:
                stacked = np.stack([obs.get(a, blank) for a in names])[None]
                act = policy.act(stacked)[0]
                obs, *_ = env.step({a: act[i] for i, a in enumerate(names) if a in env.agents})
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    ap.add_argument("--quick", action="store_true", help="smoke test: 10 episodes, obstacles 1..2, one repeat")
    ap.add_argument("--episodes", type=int, default=None, help="episodes per cell (default 100)")
    ap.add_argument("--repeats", type=int, default=None, help="runs of each (default 1: the loop takes minutes)")
    args = ap.parse_args()
    episodes = args.episodes or (10 if args.quick else 100)
    repeats = args.repeats or 1
    obstacles = [1, 2] if args.quick else list(range(1, 11))
    threads = torch_threads()
    machine = machine_info()
    cfg = Config()
    learner = make_learner(cfg, 2)
    policy = LoadedPolicy(cfg, learner, "fresh (untrained) actor", 0)
    results = {}
    for wingmen in (1, 4):
        times = {"batched": [], "loop": []}
        for _ in range(repeats):
            times["batched"].append(batched(policy, wingmen, obstacles, episodes))
            times["loop"].append(loop(policy, wingmen, obstacles, episodes))
        med = {k: statistics.median(v) for k, v in times.items()}
        results[str(wingmen)] = {"batched_s": med["batched"], "loop_s": med["loop"], "speedup": med["loop"] / med["batched"],
                                 "runs": times}
        if not args.json:
            print(f"{wingmen} wingmen: batched {med['batched']:.1f} s, loop {med['loop']:.1f} s", flush=True)
    out = {"benchmark": "eval", "episodes_per_cell": episodes, "obstacles": obstacles, "dt": 0.1, "repeats": repeats,
           "torch_threads": threads, "wingmen": results,
           "batched_under_60s": all(r["batched_s"] < 60 for r in results.values()), "machine": machine}
    print(json.dumps(rounded(out)))


if __name__ == "__main__":
    main()
