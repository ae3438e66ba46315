"""Copy the best run of each algorithm to runs/reference/<name>/ (small: no replay, actors only).

    python scripts/ship_reference.py runs/repro [--replace]

The best run is the one with the highest mean MSR over the rows of its validation evaluation
(eval seed 9001, not the reported 2026; scripts/results.py `best_seed`), among the groups that
ship under one name (SHIP_AS): the baselines ship from their groups trained with the defaults
(masac-defaults as `masac`, maddpg-defaults as `maddpg`, session 12), like for like with
masac-ca, and each shipped group is pooled with its runs from before session 22's t_go floor
(`*-floor1`, session 23). A shipped reference that already holds a validation evaluation is
replaced only by a better run on it (ties: higher mean FKR), so re-running this on a folder
with fewer groups never ships a worse policy; `--replace` ships the folder's best regardless.
"""

import argparse
from pathlib import Path

import h5py
from results import best_seed, collect, run_score  # scripts/results.py

from swarmctl.store.evalstore import load_evals
from swarmctl.store.reference import write_reference

NOT_SHIPPED = ("random", "masac-ca-autograd", "masac-ca-s8", "masac-ca-nonorm", "masac-ca-paperobs", "masac-ca-1step",
               "masac-ca-mixed", "masac-ca-dtgo", "masac-ca+-s8", "masac", "maddpg")  # nothing to ship; ablations, old baselines
SHIP_AS = {"masac-defaults": "masac", "maddpg-defaults": "maddpg", "masac-ca-floor1": "masac-ca", "masac-ca+-floor1": "masac-ca+",
           "masac-defaults-floor1": "masac", "maddpg-defaults-floor1": "maddpg",
           "masac-ca-plan-ttc": "masac-ca-plan"}  # group -> runs/reference/<name>


def validation_score(run_dir: Path) -> tuple[float, float] | None:
    """(mean MSR, mean FKR) over the cells of the run's `validation` evaluation, or None."""
    with h5py.File(run_dir / "run.h5", "r", locking=False) as f:
        return run_score(load_evals(f), "validation")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--dest", type=Path, default=Path("runs/reference"))
    ap.add_argument("--replace", action="store_true", help="ship the folder's best even where the shipped run is better")
    args = ap.parse_args()
    best: dict[str, tuple] = {}  # name -> (score, run dir)
    for algo, runs in collect(args.root).items():
        seed = best_seed(runs)
        if algo in NOT_SHIPPED or seed is None:
            continue
        cand = (run_score(runs[seed]["evals"], "validation") or (-1.0, -1.0), str(args.root / f"{algo}-s{seed}"))
        name = SHIP_AS.get(algo, algo)
        best[name] = max(best.get(name, cand), cand)
    for name, (score, src) in best.items():
        dest = args.dest / name
        shipped = validation_score(dest) if (dest / "run.h5").exists() and not args.replace else None
        if shipped is not None and shipped >= score:
            print(f"{name}: kept {dest} (validation MSR {shipped[0]:.1%} >= {score[0]:.1%} of {src})")
            continue
        write_reference(Path(src), dest)
        print(f"{name}: {src} -> {dest} (validation MSR {score[0]:.1%})")


if __name__ == "__main__":
    main()
