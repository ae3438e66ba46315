"""`swarmctl pick`: evaluate several runs on a validation seed and keep the best."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.table import Table

from swarmctl.cli.common import check_seed, fail, out_console, user_errors
from swarmctl.selection import VALIDATION_LABEL, VALIDATION_SEED


def pick(
    runs: List[Path] = typer.Argument(..., help="Run folders to choose from (e.g. one per training seed)."),
    seed: int = typer.Option(VALIDATION_SEED, "--seed", help="Validation seed: use one you never report results on."),
    wingmen: str = typer.Option("1..5", "--wingmen", help="Wingmen counts (Table 4's rows): 1..5, 1,3 or 2."),
    episodes: int = typer.Option(100, "--episodes", help="Episodes per wingmen count."),
    robust: Optional[str] = typer.Option(None, "--robust", help="Also fly the robustness test (10 zones, perturbed goal) with these wingmen counts, e.g. 1,3; its rows join the score (stored as <label>-robust)."),
    label: str = typer.Option(VALIDATION_LABEL, "--label", help="Name under /eval in each run.h5."),
    copy: Optional[Path] = typer.Option(None, "--copy", help="Copy the best run here as a small reference run (a new folder)."),
    as_json: bool = typer.Option(False, "--json", help="Print the ranking as a JSON list, best first."),
) -> None:
    """Rank runs on a validation seed, best first, and optionally copy the best.

    The score is the mean MSR over Table 4's rows (1 zone, dt 0.1 s) and, with --robust, the
    robustness test's (10 zones, goal perturbed in frames 80-180); each evaluation is stored
    in its run.h5 (docs/learning.md, session 15: one run's outcome is a draw, the best of a few
    seeds on a validation seed is a better policy, honestly reported on another seed)."""
    from swarmctl.selection import rank_runs
    from swarmctl.sweep import parse_counts

    check_seed(seed)
    if copy is not None and copy.exists():
        fail(f"--copy {copy}: already exists (give a new folder)")
    console = Console(stderr=True)
    with user_errors():
        ks = parse_counts(wingmen, "--wingmen", minimum=1)
        rs = parse_counts(robust, "--robust", minimum=1) if robust is not None else []
        with console.status(f"validating {len(runs)} runs x {len(ks) + len(rs)} rows x {episodes} episodes, seed {seed}") as status:
            done = []
            ranked = rank_runs(runs, seed=seed, wingmen=ks, episodes=episodes, label=label, robust=tuple(rs),
                               on_run=lambda r: (done.append(r), status.update(f"validated {len(done)}/{len(runs)}: {r.run}")))
        if copy is not None:
            from swarmctl.store.reference import write_reference

            write_reference(ranked[0].run, copy)
    if as_json:
        typer.echo(json.dumps([{"run": str(r.run), "algo": r.algo, "episodes_trained": r.episodes_trained, "wingmen": list(r.wingmen),
                                "msr": list(r.msr), "fkr": list(r.fkr), "robust_wingmen": list(r.robust_wingmen),
                                "robust_msr": list(r.robust_msr), "robust_fkr": list(r.robust_fkr), "score": r.score} for r in ranked]))
        return
    robust_title = "; robustness R: 10 zones, perturbed goal" if rs else ""
    table = Table(title=f"validation: seed {seed}, 1 zone{robust_title}, dt 0.1 s, {episodes} episodes per row (MSR)")
    for col in ("rank", "run", "algo", "episodes", *(f"K={k}" for k in ks), *(f"R K={k}" for k in rs), "mean"):
        table.add_column(col, justify="left" if col in ("run", "algo") else "right", overflow="fold")
    for i, r in enumerate(ranked, 1):
        table.add_row(str(i), str(r.run), r.algo, str(r.episodes_trained), *(f"{m:.0%}" for m in r.msr + r.robust_msr), f"[bold]{r.score:.1%}[/]")
    out_console().print(table)
    tail = f"; copied to {copy}" if copy is not None else ""
    out_console().print(f"best: {ranked[0].run} ({ranked[0].score:.1%}){tail}. Report it on another seed, e.g. "
                        f"swarmctl eval --run {copy or ranked[0].run} --wingmen 1..5 --seed 2026", markup=False, highlight=False)
