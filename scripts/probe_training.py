"""Reward-tuning probe: train in-process and print, every 50 episodes, the outcome mix and the
per-term returns of each role (unweighted), so the effect of a weight is visible early.

    python scripts/probe_training.py NAME SEED EPISODES [section.key=value ...]

Environment: PROBE_ALGO (default masac-ca) picks the algorithm; PROBE_OBS (paper | plus)
then sets env.observation, for ablations such as masac-ca+'s reward with the paper's
observation.

Runs go to /tmp/probe/NAME-sSEED (scratch, not runs/). Used to choose the reward weights
recorded in docs/learning.md.
"""

import os
import sys
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmctl.config import TERMS, load_config
from swarmctl.env.metrics import OUTCOMES
from swarmctl.training import Trainer, resolve_algo, torch_threads


def main() -> None:
    name, seed, episodes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    algo = os.environ.get("PROBE_ALGO", "masac-ca")
    cfg = resolve_algo(load_config(None, [f"train.episodes={episodes}", f"train.seed={seed}", *sys.argv[4:]]), algo)
    if "PROBE_OBS" in os.environ:
        cfg = replace(cfg, env=replace(cfg.env, observation=os.environ["PROBE_OBS"]))
    run_dir = Path(f"/tmp/probe/{name}-s{seed}")
    shutil.rmtree(run_dir, ignore_errors=True)
    torch_threads()
    trainer = Trainer.create(cfg, run_dir)
    start = time.time()

    def report(p) -> None:
        if p.episode % 50:
            return
        eps = trainer.file.f["episodes"]
        last = slice(p.episode - 50, p.episode)
        mix = dict(zip(OUTCOMES, np.bincount(eps["outcome"][last], minlength=len(OUTCOMES)).tolist()))
        print(f"ep {p.episode} {time.time() - start:.0f}s success {eps['success'][last].mean():.2f} {mix} "
              f"fkr {eps['fkr'][last].mean():.2f} {p.updates_per_s:.0f} upd/s", flush=True)
        for role in ("leader", "wingmen"):
            terms = eps[f"terms_{role}"][last].mean(axis=0)
            print(f"   {role}: " + " ".join(f"{n} {v:.0f}" for n, v in zip(TERMS, terms) if v), flush=True)

    trainer.run(on_episode=report)


if __name__ == "__main__":
    main()
