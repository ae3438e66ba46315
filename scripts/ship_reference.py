"""Copy the best seed of each algorithm to runs/reference/<algo>/ (small: no replay, actors only).

    python scripts/ship_reference.py runs/repro

The best seed is the one with the highest mean MSR over the rows of its validation evaluation
(eval seed 9001, not the reported 2026; scripts/results.py `best_seed`).
The baselines ship from their groups trained with the defaults (SHIP_AS: masac-defaults as
`masac`, maddpg-defaults as `maddpg`, session 12), like for like with masac-ca.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

from swarmctl.store.reference import write_reference

NOT_SHIPPED = ("random", "masac-ca-autograd", "masac-ca-s8", "masac-ca-nonorm", "masac-ca-paperobs", "masac-ca-1step", "masac-ca-mixed",
               "masac-ca-dtgo", "masac-ca+-s8", "masac", "maddpg")  # nothing to ship; the ablations and old baselines (results.md)
SHIP_AS = {"masac-defaults": "masac", "maddpg-defaults": "maddpg"}  # group -> runs/reference/<name>


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--dest", type=Path, default=Path("runs/reference"))
    args = ap.parse_args()
    out = subprocess.run([sys.executable, str(Path(__file__).with_name("results.py")), str(args.root), "--json"],
                         capture_output=True, text=True, check=True).stdout
    for algo, info in json.loads(out).items():
        if algo in NOT_SHIPPED or info["best_seed"] is None:
            continue
        src, dest = args.root / f"{algo}-s{info['best_seed']}", args.dest / SHIP_AS.get(algo, algo)
        write_reference(src, dest)
        print(f"{algo}: {src} -> {dest}")


if __name__ == "__main__":
    main()
