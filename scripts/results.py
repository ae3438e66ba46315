"""Aggregate stored evaluations of many runs into docs/results.md's tables (markdown on stdout).

    python scripts/results.py runs/repro [--json]

Reads every `<algo>-s<seed>/run.h5` under the folder (and `random/`), takes its
evaluations `table4` (1..5 wingmen), `robust` (10 obstacles, perturbed goal), `robust-shield` (the
same with the geofence shield, 1 and 3 wingmen) and `sweep`
(1..10 obstacles), and prints per algorithm the mean and standard deviation across seeds
of MSR, FKR, J_T, J_S, J_C, J_CN and J_A, the wall time of each training, and the seed
with the best mean MSR over the rows of its validation evaluations on eval seed 9001
(`validation`: 1..5 wingmen, 1 zone; with `validation-robust`, the robustness test with 1 and
3 wingmen, where every run of the group has it, session 36; Table 4's rows for groups
evaluated before session 15), the one shipped as runs/reference/<algo>.

An evaluation labelled `<label>@<tag>` (e.g. `table4@sat`, the same rows flown with
`swarmctl eval --set env.plan_saturate=true`, session 43) counts as evaluation `<label>` of a
group `<algo>@<tag>`: the same trainings flown another way, so a table shows both side by side.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import h5py
import numpy as np

from swarmctl.store.evalstore import load_evals

METRICS = (("msr", "MSR %", 100.0), ("fkr", "FKR %", 100.0), ("duration", "J_T", 1.0), ("path_length", "J_S m", 1.0),
           ("energy", "J_C", 1.0), ("collisions", "J_CN", 1.0), ("abruptness", "J_A", 1.0))
PAPER_TABLE4 = {  # Hu et al. 2025, Table 4 (MSR %, FKR %), rows 2-5 read as wingmen, as the abstract does
    "masac-ca": {2: (99.0, 59.68), 3: (99.0, 40.91), 4: (99.0, 33.81), 5: (99.0, 26.29)},
    "masac": {2: (87.0, 22.83), 3: (83.0, 10.77), 4: (83.0, 1.75), 5: (87.0, 1.57)},
    "maddpg": {2: (0.0, 5.55), 3: (0.0, 1.11), 4: (97.0, 1.96), 5: (0.0, 0.13)},
    "random": {2: (0.0, 7.10), 3: (0.0, 1.54), 4: (0.0, 0.35), 5: (0.0, 0.15)},
}


def split_flown(algo: str, evals: dict) -> dict[str, dict]:
    """A run's evaluations by group: {algo: {label: ev}} for plain labels, plus
    {f"{algo}@{tag}": {label: ev}} for labels `label@tag` (the run flown another way)."""
    groups: dict = defaultdict(dict)
    for label, ev in evals.items():
        base, _, tag = label.partition("@")
        groups[f"{algo}@{tag}" if tag else algo][base] = ev
    groups.setdefault(algo, {})
    return dict(groups)


def collect(root: Path) -> dict:
    """{algo: {seed: {"evals": ..., "wall_time": s, "success_last_100": ...}}}; a run's
    `<label>@<tag>` evaluations make it a run of group `<algo>@<tag>` too (`split_flown`)."""
    out: dict = defaultdict(dict)
    for h5 in sorted(root.glob("*/run.h5")):
        m = re.fullmatch(r"(.+)-s(\d+)", h5.parent.name)
        algo, seed = (m.group(1), int(m.group(2))) if m else (h5.parent.name, 0)
        with h5py.File(h5, "r", locking=False) as f:
            evals = load_evals(f)
            eps = f["episodes"]
            success = eps["success"][...] if "success" in eps else np.zeros(0)
            wall = float(f["counters"].attrs.get("wall_time", np.nan))
        for group, group_evals in split_flown(algo, evals).items():
            out[group][seed] = {"evals": group_evals, "wall_time": wall, "episodes": int(len(success)),
                                "success_last_100": float(success[-100:].mean()) if len(success) else None}
    order = ["masac-ca-default", "masac-ca-default@sat", "masac-ca-default-sat", "masac-ca-default-mixed", "masac-ca-default-mixed@sat",
             "masac-ca-default-mixed5", "masac-ca-default-mixed5@sat", "masac-ca-default-mixed5r", "masac-ca-default-mixed5r@sat", "masac-ca", "masac-ca-floor1", "masac-ca-autograd",
             "masac-ca-s8", "masac-ca-nonorm", "masac-ca-paperobs", "masac-ca-1step", "masac-ca-mixed", "masac-ca-dtgo", "masac-ca-compiled",
             "masac-ca+", "masac-ca+-floor1", "masac-ca+-s8", "masac", "masac-defaults", "masac-defaults-floor1", "maddpg", "maddpg-defaults",
             "maddpg-defaults-floor1", "random"]
    rank = {a: i for i, a in enumerate(order)}
    other = rank["masac-ca+"] - 0.5  # groups not listed (the planner's) go after masac-ca-compiled
    return {a: dict(sorted(out[a].items())) for a in sorted(out, key=lambda a: (rank.get(a, other), a))}


def cell_stats(runs: dict, label: str, key_of) -> dict:
    """{cell key: {metric: (mean, std, n)}} across seeds for evaluation `label`."""
    acc: dict = defaultdict(lambda: defaultdict(list))
    for r in runs.values():
        ev = r["evals"].get(label)
        if ev is None:
            continue
        for c in ev["cells"]:
            for name, _, _ in METRICS:
                acc[key_of(c)][name].append(c[name])
    return {k: {n: (float(np.mean(v)), float(np.std(v)), len(v)) for n, v in d.items()} for k, d in sorted(acc.items())}


def fmt(stat, scale: float) -> str:
    mean, std, n = stat
    return f"{mean * scale:.1f} ± {std * scale:.1f}" if n > 1 else f"{mean * scale:.1f}"


VALIDATION = ("validation", "validation-robust")  # eval seed 9001: Table 4's rows, the robustness test's (session 36)


def run_score(evals: dict, label: str | tuple[str, ...]) -> tuple[float, float] | None:
    """(mean MSR, mean FKR), fractions, over the cells of a run's evaluation(s) `label` (one
    label or several, pooled cell by cell), or None if it lacks any of them."""
    labels = (label,) if isinstance(label, str) else tuple(label)
    if not labels or not all(evals.get(lb) for lb in labels):
        return None
    cells = [c for lb in labels for c in evals[lb]["cells"]]
    return float(np.mean([c["msr"] for c in cells])), float(np.mean([c["fkr"] for c in cells]))


def validation_labels(evals_of_runs: list[dict]) -> tuple[str, ...]:
    """The validation evaluations every run given carries: both of VALIDATION, `validation`
    alone, or () (then groups fall back to Table 4)."""
    for labels in (VALIDATION, VALIDATION[:1]):
        if evals_of_runs and all(all(ev.get(lb) for lb in labels) for ev in evals_of_runs):
            return labels
    return ()


def best_seed(runs: dict) -> int | None:
    """The seed whose rows of its validation evaluations (eval seed 9001, never reported; the
    robustness rows too where every run of the group has them) have the highest mean MSR
    (ties: higher mean FKR), or, for a group with no validation evaluations, of its Table 4
    rows. Picking on the validation seed keeps the picked run's Table 4 and robustness rows
    (seed 2026) an honest estimate of what the pick flies."""
    labels = validation_labels([r["evals"] for r in runs.values()]) or ("table4",)
    scored = [(*score, -seed, seed) for seed, r in runs.items() if (score := run_score(r["evals"], labels))]
    return max(scored)[-1] if scored else None


def markdown(data: dict) -> str:
    lines = []
    for label, title, key_of, key_name in (
        ("table4", "Table 4 analogue (1 obstacle, dt 0.1 s, 100 episodes per row and seed)", lambda c: c["wingmen"], "wingmen"),
        ("robust", "Robustness: 10 obstacles, goal perturbed in frames 80-180", lambda c: c["wingmen"], "wingmen"),
        ("robust-shield", "Robustness with the geofence shield (2 s, 100 m; not in the paper)", lambda c: c["wingmen"], "wingmen"),
        ("sweep", "Obstacle-density sweep (dt 1 s)", lambda c: c["obstacles"], "obstacles"),
    ):
        paper = label == "table4"
        extra = " paper MSR / FKR % |" if paper else ""
        lines += [f"### {title}", "", f"| algo | seeds | {key_name} | " + " | ".join(h for _, h, _ in METRICS) + " |" + extra,
                  "|---" * (3 + len(METRICS) + paper) + "|"]
        for algo, runs in data.items():
            stats = cell_stats(runs, label, key_of)
            for k, st in stats.items():
                n = st["msr"][2]
                row = f"| {algo} | {n} | {k} | " + " | ".join(fmt(st[name], s) for name, _, s in METRICS) + " |"
                if paper:
                    ref = PAPER_TABLE4.get(algo, {}).get(k)
                    row += f" {ref[0]:.1f} / {ref[1]:.2f} |" if ref else " - |"
                lines.append(row)
        lines.append("")
    lines += ["### Trainings", "", "| algo | seed | episodes | training success, last 100 | wall time (s) |", "|---|---|---|---|---|"]
    for algo, runs in data.items():
        if "@" in algo:
            continue  # the same trainings as the group's without the tag
        for seed, r in sorted(runs.items()):
            sl = "-" if r["success_last_100"] is None else f"{r['success_last_100']:.0%}"
            lines.append(f"| {algo} | {seed} | {r['episodes']} | {sl} | {r['wall_time']:.0f} |")
    lines += ["", "Best seed per algorithm (mean MSR of its validation evaluations, eval seed 9001, with the robustness rows where the group has them; of Table 4 where a group has none): " + ", ".join(f"{a}: {best_seed(r)}" for a, r in data.items()), ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    data = collect(args.root)
    if args.json:
        print(json.dumps({a: {"best_seed": best_seed(r), "table4": cell_stats(r, "table4", lambda c: c["wingmen"])} for a, r in data.items()}))
    else:
        print(markdown(data))


if __name__ == "__main__":
    main()
