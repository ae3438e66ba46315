"""Copy the best run of each algorithm to runs/reference/<name>/ (small: no replay, actors only).

    python scripts/ship_reference.py runs/repro [--replace]
    python scripts/ship_reference.py --copy RUN NAME [--flown-with env.key=value ...]
    python scripts/ship_reference.py --compact runs/reference/NAME ...

The best run is the one with the highest mean MSR over the rows of its validation evaluations
(eval seed 9001, not the reported 2026: Table 4's rows and, where the group has them, the
robustness test's; scripts/results.py `best_seed`), among the groups that
ship under one name (SHIP_AS): the baselines ship from their groups trained with the defaults
(masac-defaults as `masac`, maddpg-defaults as `maddpg`, session 12), like for like with
masac-ca, and each shipped group is pooled with its runs from before session 22's t_go floor
(`*-floor1`, session 23). A shipped reference that already holds a validation evaluation is
replaced only by a better run on the validation evaluations both carry (ties: higher mean
FKR), so re-running this on a folder with fewer groups never ships a worse policy; `--replace`
ships the folder's best regardless.

`--copy RUN NAME` ships one run as runs/reference/NAME; with `--flown-with` (session 40) the
copy is flown under those env settings (`swarmctl.store.reference.write_reference`), e.g. a
policy trained with the planner's plain sine flown with `env.plan_saturate=true`; its stored
evaluations are left out (evaluate the copy afresh). `--compact DIR ...` (session 41) re-stores
each DIR/run.h5 in place after such evaluations (`swarmctl.store.reference.compact`: a freshly
evaluated copy holds its evaluations' space several times over).
"""

import argparse
import sys
from pathlib import Path

import h5py
from results import VALIDATION, best_seed, collect, run_score  # scripts/results.py

from swarmctl.errors import SwarmctlError
from swarmctl.store.evalstore import load_evals
from swarmctl.store.reference import compact, write_reference

NOT_SHIPPED = ("random", "masac-ca-autograd", "masac-ca-s8", "masac-ca-nonorm", "masac-ca-paperobs", "masac-ca-1step",
               "masac-ca-mixed", "masac-ca-dtgo", "masac-ca+-s8", "masac", "maddpg",
               "masac-ca+-plan5", "masac-ca+-plan-gate", "masac-ca+-plan-1600",
               "masac-ca+-plan-slot", "masac-ca+-plan-clear", "masac-ca+-plan-clear-1600",
               "masac-ca+-plan-track", "masac-ca+-plan-hold", "masac-ca+-plan-saturate", "masac-ca-plan-saturate",
               "masac-ca+-plan-clear-saturate")  # nothing to ship; ablations, old baselines
SHIP_AS = {"masac-defaults": "masac", "maddpg-defaults": "maddpg", "masac-ca-floor1": "masac-ca", "masac-ca+-floor1": "masac-ca+",
           "masac-defaults-floor1": "masac", "maddpg-defaults-floor1": "maddpg",
           "masac-ca-plan-ttc": "masac-ca-plan", "masac-ca-plan-1200": "masac-ca-plan"}  # group -> runs/reference/<name>


def load_run_evals(run_dir: Path) -> dict:
    """The evaluations stored in a run's run.h5 ({label: {"cells": [...], ...}})."""
    with h5py.File(run_dir / "run.h5", "r", locking=False) as f:
        return load_evals(f)


def validation_score(run_dir: Path, labels: tuple[str, ...] = VALIDATION[:1]) -> tuple[float, float] | None:
    """(mean MSR, mean FKR) over the cells of the run's validation evaluations `labels`, or
    None if it lacks one."""
    return run_score(load_run_evals(run_dir), labels)


def common_labels(a: dict, b: dict) -> tuple[str, ...]:
    """The validation evaluations two runs' evals both carry (VALIDATION's order)."""
    return tuple(lb for lb in VALIDATION if a.get(lb) and b.get(lb))


def compare(a: dict, b: dict) -> tuple[tuple[float, float] | None, tuple[float, float] | None, tuple[str, ...]]:
    """Two runs' evals scored like for like: ((MSR, FKR) of a, of b, the labels), on the
    validation evaluations both carry; (None, None, ()) where they share none."""
    labels = common_labels(a, b)
    return run_score(a, labels), run_score(b, labels), labels


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, nargs="?")
    ap.add_argument("--dest", type=Path, default=Path("runs/reference"))
    ap.add_argument("--replace", action="store_true", help="ship the folder's best even where the shipped run is better")
    ap.add_argument("--copy", nargs=2, metavar=("RUN", "NAME"), help="ship RUN as DEST/NAME")
    ap.add_argument("--flown-with", nargs="+", default=[], metavar="env.key=value", help="with --copy: fly the copy so")
    ap.add_argument("--compact", nargs="+", type=Path, default=[], metavar="DIR", help="re-store DIR/run.h5 compactly, in place")
    args = ap.parse_args()
    try:
        ship(args, ap)
    except SwarmctlError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def ship(args: argparse.Namespace, ap: argparse.ArgumentParser) -> None:
    """What main's arguments ask: --compact, --copy, or the best run of each group of args.root."""
    if args.compact:
        for run_dir in args.compact:
            before, after = compact(run_dir / "run.h5")
            print(f"{run_dir}: run.h5 {before / 1e6:.1f} -> {after / 1e6:.1f} MB")
        return
    if args.copy:
        write_reference(Path(args.copy[0]), args.dest / args.copy[1], flown_with=args.flown_with)
        print(f"{args.copy[1]}: {args.copy[0]} -> {args.dest / args.copy[1]}" + (f" flown with {'; '.join(args.flown_with)}"
                                                                                  if args.flown_with else ""))
        return
    if args.root is None:
        ap.error("give a folder of runs, or --copy RUN NAME")
    best: dict[str, tuple[str, dict]] = {}  # name -> (run dir, its evals)
    for algo, runs in collect(args.root).items():
        seed = best_seed(runs)
        if algo in NOT_SHIPPED or seed is None:
            continue
        name, cand = SHIP_AS.get(algo, algo), (str(args.root / f"{algo}-s{seed}"), runs[seed]["evals"])
        if name in best:  # pooled groups: the better pick on the validation rows both carry
            mine, theirs, _ = compare(cand[1], best[name][1])
            if mine is None or mine <= theirs:
                continue
        best[name] = cand
    for name, (src, evals) in best.items():
        dest = args.dest / name
        score, shipped, labels = compare(evals, load_run_evals(dest)) if (dest / "run.h5").exists() else (None, None, ())
        if shipped is not None and shipped >= score and not args.replace:
            print(f"{name}: kept {dest} (validation MSR {shipped[0]:.1%} >= {score[0]:.1%} of {src}; {' + '.join(labels)})")
            continue
        write_reference(Path(src), dest)
        own = run_score(evals, common_labels(evals, evals))
        print(f"{name}: {src} -> {dest}" + (f" (validation MSR {own[0]:.1%})" if own else ""))


if __name__ == "__main__":
    main()
