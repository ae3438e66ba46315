"""Picking the best of several trained runs on a validation seed (`swarmctl pick`).

    ranked = rank_runs([Path("runs/fast-s0"), Path("runs/fast-s1")], seed=9001)
    best = ranked[0]                  # Ranked(run, algo, episodes_trained, msr per wingmen count, score)

One run's outcome is a wide draw (docs/learning.md, sessions 14-15), but its quality is a
stable property of its policy: the mean MSR over Table 4's rows on one evaluation seed
predicts it on another with correlation 0.99. So training a few seeds and keeping the best on
a *validation* seed, one never used to report results, gives a better policy whose numbers on
the reporting seed stay honest. The validation seed 9001 and the Table 4 protocol (1..5
wingmen, 1 zone, dt 0.1 s, 100 episodes per row) are `scripts/reproduce.sh`'s; with `robust`
the robustness test's rows (10 zones, goal perturbed in frames 80-180, 1 and 3 wingmen) on the
same seed join the score (stored under `<label>-robust`; session 36: Table 4's rows alone
saturate at 100 % for the planner's policies, which then differ only among the zones).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from swarmctl.errors import SwarmctlError

VALIDATION_SEED = 9001  # never used to report a result
VALIDATION_LABEL = "validation"
ROBUST_ZONES = 10  # the robustness test's zone count (the paper's Figure 9)


@dataclass(frozen=True)
class Ranked:
    """One run's validation result. msr: (K,) success fraction per wingmen count in
    `wingmen` order; fkr: (K,) formation-keeping fraction; robust_msr, robust_fkr: (R,) the
    same on the robustness test per count in `robust_wingmen` (R = 0: not flown);
    score = mean MSR over all K + R rows."""

    run: Path
    algo: str
    episodes_trained: int
    wingmen: tuple[int, ...]
    msr: tuple[float, ...]
    fkr: tuple[float, ...]
    robust_wingmen: tuple[int, ...] = ()
    robust_msr: tuple[float, ...] = ()
    robust_fkr: tuple[float, ...] = ()

    @property
    def score(self) -> float:
        """Mean MSR over every row flown (fraction in [0, 1]); ties go to the higher mean FKR."""
        return float(np.mean(self.msr + self.robust_msr))

    @property
    def mean_fkr(self) -> float:
        """Mean FKR over every row flown (fraction in [0, 1]), the tie-break."""
        return float(np.mean(self.fkr + self.robust_fkr))


def rank_runs(runs: list[Path], *, seed: int = VALIDATION_SEED, wingmen: list[int] | tuple[int, ...] = (1, 2, 3, 4, 5), episodes: int = 100,
              dt: float = 0.1, label: str | None = VALIDATION_LABEL, robust: tuple[int, ...] = (),
              on_run: Callable[[Ranked], None] | None = None) -> list[Ranked]:
    """Evaluate each run's policy (`latest`, deterministic) with 1 zone on every wingmen count
    (`episodes` episodes each, evaluation seed `seed`, step `dt` s) and, for each count in
    `robust`, on the robustness test (ROBUST_ZONES zones, perturbed goal); store them in the
    run's run.h5 under `label` and `label`-robust (None: store nothing) and return the runs
    best first (by `Ranked.score`, then mean FKR, then the order given). SwarmctlError (one
    line) for a run that cannot be evaluated, before anything is stored."""
    from swarmctl.policy import load_policy
    from swarmctl.store.evalstore import check_label, check_writable, eval_attrs, save_eval
    from swarmctl.sweep import evaluate_grid

    if not runs:
        raise SwarmctlError("give at least one run folder")
    if len(set(map(Path.resolve, runs))) != len(runs):
        raise SwarmctlError("a run folder is given twice")
    if episodes < 1:
        raise SwarmctlError(f"--episodes must be >= 1, got {episodes}")
    if label is not None:
        check_label(label)
        if robust:
            check_label(f"{label}-robust")
    policies = [load_policy(run) for run in runs]  # every run is checked before any work
    for run, pol in zip(runs, policies):
        if pol.learner is None:
            raise SwarmctlError(f"{run} is the random policy: nothing to pick")
        if label is not None:
            check_writable(run)
    ranked = []
    for run, pol in zip(runs, policies):
        table4 = evaluate_grid(pol, [(k, 1) for k in wingmen], episodes=episodes, seed=seed, dt=dt, keep=0)
        rob = evaluate_grid(pol, [(k, ROBUST_ZONES) for k in robust], episodes=episodes, seed=seed, dt=dt, perturb_goal=True, keep=0)
        if label is not None:
            attrs = eval_attrs(pol, checkpoint="latest", dt=dt, seed=seed, episodes=episodes)
            save_eval(run / "run.h5", label, table4, attrs)
            if robust:
                save_eval(run / "run.h5", f"{label}-robust", rob, {**attrs, "perturb_goal": True})
        t4, rb = [c.summary() for c in table4], [c.summary() for c in rob]
        r = Ranked(run, pol.algo, pol.episodes_trained, tuple(wingmen),
                   msr=tuple(s["msr"] for s in t4), fkr=tuple(s["fkr"] for s in t4),
                   robust_wingmen=tuple(robust), robust_msr=tuple(s["msr"] for s in rb), robust_fkr=tuple(s["fkr"] for s in rb))
        ranked.append(r)
        if on_run is not None:
            on_run(r)
    order = sorted(range(len(ranked)), key=lambda i: (-ranked[i].score, -ranked[i].mean_fkr, i))
    return [ranked[i] for i in order]
