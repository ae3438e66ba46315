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
    by: str = typer.Option("msr", "--by", help="msr: rank by the mean MSR; fkr: the runs at --min-msr / --min-robust first, by mean FKR over Table 4's rows."),
    min_msr: float = typer.Option(0.0, "--min-msr", help="Eligible only with every Table 4 row's MSR at least this (fraction, e.g. 0.99)."),
    min_robust: float = typer.Option(0.0, "--min-robust", help="Eligible only with every robustness row's MSR at least this (fraction)."),
    sets: Optional[List[str]] = typer.Option(None, "--set", help="env.key=value: fly every run under this env setting (repeatable; --copy carries it)."),
    copy: Optional[Path] = typer.Option(None, "--copy", help="Copy the best run here as a small reference run (a new folder)."),
    as_json: bool = typer.Option(False, "--json", help="Print the ranking as a JSON list, best first."),
) -> None:
    """Rank runs on a validation seed, best first, and optionally copy the best.

    The score is the mean MSR over Table 4's rows (1 zone, dt 0.1 s) and, with --robust, the
    robustness test's (10 zones, goal perturbed in frames 80-180); each evaluation is stored
    in its run.h5 (docs/learning.md, session 15: one run's outcome is a draw, the best of a few
    seeds on a validation seed is a better policy, honestly reported on another seed). With
    --by fkr the runs whose every row meets --min-msr (Table 4) and --min-robust (robustness)
    come first, most formation keeping first (mean FKR over Table 4's rows); --set flies
    every run under env settings, and --copy carries them into the copy."""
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
                               on_run=lambda r: (done.append(r), status.update(f"validated {len(done)}/{len(runs)}: {r.run}")),
                               by=by, min_msr=min_msr, min_robust=min_robust, flown_with=tuple(sets or ()))
        if copy is not None:
            from swarmctl.store.reference import write_reference

            if not ranked[0].eligible:
                fail(f"--copy: no run meets --min-msr {min_msr:g} / --min-robust {min_robust:g}; nothing copied")
            write_reference(ranked[0].run, copy, flown_with=tuple(sets or ()))
    if as_json:
        typer.echo(json.dumps([{"run": str(r.run), "algo": r.algo, "episodes_trained": r.episodes_trained, "wingmen": list(r.wingmen),
                                "msr": list(r.msr), "fkr": list(r.fkr), "robust_wingmen": list(r.robust_wingmen),
                                "robust_msr": list(r.robust_msr), "robust_fkr": list(r.robust_fkr), "score": r.score,
                                "table4_fkr": r.table4_fkr, "eligible": r.eligible} for r in ranked]))
        return
    robust_title = "; robustness R: 10 zones, perturbed goal" if rs else ""
    table = Table(title=f"validation: seed {seed}, 1 zone{robust_title}, dt 0.1 s, {episodes} episodes per row (MSR)")
    gated = by == "fkr" or min_msr > 0 or min_robust > 0
    extra = ("FKR", "eligible") if gated else ()
    for col in ("rank", "run", "algo", "episodes", *(f"K={k}" for k in ks), *(f"R K={k}" for k in rs), "mean", *extra):
        table.add_column(col, justify="left" if col in ("run", "algo") else "right", overflow="fold")
    for i, r in enumerate(ranked, 1):
        more = (f"{r.table4_fkr:.1%}", "yes" if r.eligible else "no") if gated else ()
        table.add_row(str(i), str(r.run), r.algo, str(r.episodes_trained), *(f"{m:.1%}" if episodes > 100 else f"{m:.0%}" for m in r.msr + r.robust_msr),
                      f"[bold]{r.score:.1%}[/]", *more)
    out_console().print(table)
    tail = f"; copied to {copy}" if copy is not None else ""
    fkr = f", FKR {ranked[0].table4_fkr:.1%}" if gated else ""
    out_console().print(f"best: {ranked[0].run} ({ranked[0].score:.1%}{fkr}){tail}. Report it on another seed, e.g. "
                        f"swarmctl eval --run {copy or ranked[0].run} --wingmen 1..5 --seed 2026", markup=False, highlight=False)
