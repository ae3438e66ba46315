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

`by="fkr"` (session 41) ranks for formation keeping instead: the runs whose every Table 4 row
reaches `min_msr` (and every robustness row `min_robust`) first, by their mean FKR over the
Table 4 rows, then by score; `flown_with` flies every policy under env settings
(`swarmctl.policy.flown_with`, e.g. `env.plan_saturate=true`).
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
RANK_BY = ("msr", "fkr")  # rank_runs' orders: the score (mean MSR), or formation keeping among the eligible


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
    eligible: bool = True  # every row at the thresholds rank_runs was given (min_msr, min_robust)

    @property
    def score(self) -> float:
        """Mean MSR over every row flown (fraction in [0, 1]); ties go to the higher mean FKR."""
        return float(np.mean(self.msr + self.robust_msr))

    @property
    def mean_fkr(self) -> float:
        """Mean FKR over every row flown (fraction in [0, 1]), the tie-break."""
        return float(np.mean(self.fkr + self.robust_fkr))

    @property
    def table4_fkr(self) -> float:
        """Mean FKR over the Table 4 rows only (fraction), what `by="fkr"` ranks on."""
        return float(np.mean(self.fkr))


def rank_runs(runs: list[Path], *, seed: int = VALIDATION_SEED, wingmen: list[int] | tuple[int, ...] = (1, 2, 3, 4, 5), episodes: int = 100,
              dt: float = 0.1, label: str | None = VALIDATION_LABEL, robust: tuple[int, ...] = (),
              on_run: Callable[[Ranked], None] | None = None, by: str = "msr", min_msr: float = 0.0,
              min_robust: float = 0.0, flown_with: tuple[str, ...] = ()) -> list[Ranked]:
    """Evaluate each run's policy (`latest`, deterministic) with 1 zone on every wingmen count
    (`episodes` episodes each, evaluation seed `seed`, step `dt` s) and, for each count in
    `robust`, on the robustness test (ROBUST_ZONES zones, perturbed goal); store them in the
    run's run.h5 under `label` and `label`-robust (None: store nothing) and return the runs
    best first (by `Ranked.score`, then mean FKR, then the order given; `by="fkr"`: eligible
    runs first, by `Ranked.table4_fkr`, then score). A run is eligible when each Table 4 row's
    MSR is >= `min_msr` and each robustness row's >= `min_robust` (fractions). `flown_with`:
    env overrides every policy flies under (stored as the evaluations' `flown_with`).
    SwarmctlError (one line) for a run that cannot be evaluated, before anything is stored."""
    from swarmctl.policy import flown_with as fly
    from swarmctl.policy import load_policy
    from swarmctl.store.evalstore import check_label, check_writable, eval_attrs, save_eval
    from swarmctl.sweep import evaluate_grid

    if not runs:
        raise SwarmctlError("give at least one run folder")
    if len(set(map(Path.resolve, runs))) != len(runs):
        raise SwarmctlError("a run folder is given twice")
    if episodes < 1:
        raise SwarmctlError(f"--episodes must be >= 1, got {episodes}")
    if by not in RANK_BY:
        raise SwarmctlError(f"--by must be one of {', '.join(RANK_BY)}, got {by!r}")
    for name, value in (("--min-msr", min_msr), ("--min-robust", min_robust)):
        if not 0 <= value <= 1:
            raise SwarmctlError(f"{name} must be a fraction in [0, 1], got {value:g}")
    if label is not None:
        check_label(label)
        if robust:
            check_label(f"{label}-robust")
    policies = [load_policy(run) for run in runs]  # every run is checked before any work
    if flown_with:
        policies = [fly(pol, list(flown_with)) for pol in policies]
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
            attrs = eval_attrs(pol, checkpoint="latest", dt=dt, seed=seed, episodes=episodes, flown_with=flown_with)
            save_eval(run / "run.h5", label, table4, attrs)
            if robust:
                save_eval(run / "run.h5", f"{label}-robust", rob, {**attrs, "perturb_goal": True})
        t4, rb = [c.summary() for c in table4], [c.summary() for c in rob]
        msr, robust_msr = tuple(s["msr"] for s in t4), tuple(s["msr"] for s in rb)
        r = Ranked(run, pol.algo, pol.episodes_trained, tuple(wingmen), msr=msr, fkr=tuple(s["fkr"] for s in t4),
                   robust_wingmen=tuple(robust), robust_msr=robust_msr, robust_fkr=tuple(s["fkr"] for s in rb),
                   eligible=all(m >= min_msr for m in msr) and all(m >= min_robust for m in robust_msr))
        ranked.append(r)
        if on_run is not None:
            on_run(r)
    if by == "fkr":
        order = sorted(range(len(ranked)), key=lambda i: (not ranked[i].eligible, -ranked[i].table4_fkr, -ranked[i].score, i))
    else:
        order = sorted(range(len(ranked)), key=lambda i: (not ranked[i].eligible, -ranked[i].score, -ranked[i].mean_fkr, i))
    return [ranked[i] for i in order]
