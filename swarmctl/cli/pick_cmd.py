"""`swarmctl pick`: evaluate several runs on a validation seed and keep the best."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.table import Table

from swarmctl.cli.common import fail, out_console, user_errors
from swarmctl.selection import VALIDATION_LABEL, VALIDATION_SEED


def pick(
    runs: List[Path] = typer.Argument(..., help="Run folders to choose from (e.g. one per training seed)."),
    seed: int = typer.Option(VALIDATION_SEED, "--seed", help="Validation seed: use one you never report results on."),
    wingmen: str = typer.Option("1..5", "--wingmen", help="Wingmen counts (Table 4's rows): 1..5, 1,3 or 2."),
    episodes: int = typer.Option(100, "--episodes", help="Episodes per wingmen count."),
    label: str = typer.Option(VALIDATION_LABEL, "--label", help="Name under /eval in each run.h5."),
    copy: Optional[Path] = typer.Option(None, "--copy", help="Copy the best run here as a small reference run (a new folder)."),
    as_json: bool = typer.Option(False, "--json", help="Print the ranking as a JSON list, best first."),
) -> None:
    """Rank runs on a validation seed, best first, and optionally copy the best.

    The score is the mean MSR over Table 4's rows (1 zone, dt 0.1 s); each evaluation is stored
    in its run.h5 (docs/learning.md, session 15: one run's outcome is a draw, the best of a few
    seeds on a validation seed is a better policy, honestly reported on another seed)."""
    from swarmctl.selection import rank_runs
    from swarmctl.sweep import parse_counts

    if copy is not None and copy.exists():
        fail(f"--copy {copy}: already exists (give a new folder)")
    console = Console(stderr=True)
    with user_errors():
        ks = parse_counts(wingmen, "--wingmen", minimum=1)
        with console.status(f"validating {len(runs)} runs x {len(ks)} swarm sizes x {episodes} episodes, seed {seed}") as status:
            done = []
            ranked = rank_runs(runs, seed=seed, wingmen=ks, episodes=episodes, label=label,
                               on_run=lambda r: (done.append(r), status.update(f"validated {len(done)}/{len(runs)}: {r.run}")))
        if copy is not None:
            from swarmctl.store.reference import write_reference

            write_reference(ranked[0].run, copy)
    if as_json:
        typer.echo(json.dumps([{"run": str(r.run), "algo": r.algo, "episodes_trained": r.episodes_trained, "wingmen": list(r.wingmen),
                                "msr": list(r.msr), "fkr": list(r.fkr), "score": r.score} for r in ranked]))
        return
    table = Table(title=f"validation: seed {seed}, 1 zone, dt 0.1 s, {episodes} episodes per row (MSR)")
    for col in ("rank", "run", "algo", "episodes", *(f"K={k}" for k in ks), "mean"):
        table.add_column(col, justify="left" if col in ("run", "algo") else "right", overflow="fold")
    for i, r in enumerate(ranked, 1):
        table.add_row(str(i), str(r.run), r.algo, str(r.episodes_trained), *(f"{m:.0%}" for m in r.msr), f"[bold]{r.score:.1%}[/]")
    out_console().print(table)
    tail = f"; copied to {copy}" if copy is not None else ""
    out_console().print(f"best: {ranked[0].run} ({ranked[0].score:.1%}){tail}. Report it on another seed, e.g. "
                        f"swarmctl eval --run {copy or ranked[0].run} --wingmen 1..5 --seed 2026", markup=False, highlight=False)
