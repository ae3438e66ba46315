"""`swarmctl eval`: Monte Carlo evaluation and obstacle-density sweeps, a Table 4-shaped table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from swarmctl.cli.common import check_seed, fail, out_console, user_errors
from swarmctl.sweep import FAIL_KEYS

console = Console(stderr=True)
SCENARIOS = ("paper", "random")
ACTORS = ("averaged", "live")  # which actor `--actor` flies (swarmctl.policy.load_policy)


def eval_(
    run: Optional[Path] = typer.Option(None, "--run", help="Run folder whose policy to evaluate."),
    policy: Optional[str] = typer.Option(None, "--policy", help="`random` evaluates the random policy instead of a run."),
    episodes: int = typer.Option(100, "--episodes", help="Episodes per cell."),
    obstacles: str = typer.Option("1", "--obstacles", help="Obstacle counts: 3, 1,3,5 or 1..10."),
    wingmen: Optional[str] = typer.Option(None, "--wingmen", help="Wingmen counts, same syntax (default: the run's)."),
    dt: float = typer.Option(0.1, "--dt", help="Time step in s (the paper tests at 0.1)."),
    seed: int = typer.Option(12345, "--seed", help="Seed of the evaluation episodes."),
    scenario: Optional[str] = typer.Option(None, "--scenario", help="paper or random (default: the run's)."),
    perturb_goal: bool = typer.Option(False, "--perturb-goal", help="Perturb the goal in frames 80-180 (robustness test)."),
    shield: Optional[float] = typer.Option(None, "--shield", help="Geofence shield look-ahead in s (0: off; default: the run's; not in the paper)."),
    checkpoint: str = typer.Option("latest", "--checkpoint", help="latest, best, or a snapshot ep<N> (train.snapshot_every)."),
    actor: str = typer.Option("averaged", "--actor", help="averaged (the Polyak-averaged actor, sac.policy_avg_tau) or live (the one that trained)."),
    workers: int = typer.Option(0, "--workers", help="Ray workers to spread the episodes over (0: this process)."),
    label: Optional[str] = typer.Option(None, "--label", help="Name under /eval in run.h5 (default from the options)."),
    save: bool = typer.Option(True, "--save/--no-save", help="Store the results under /eval in run.h5 (--no-save: print only)."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as a JSON list."),
    sets: Optional[list[str]] = typer.Option(None, "--set", help="env.key=value: fly the policy under this env setting "
                                             "(e.g. env.plan_saturate=true; repeatable; stored with the evaluation)."),
) -> None:
    """Evaluate a trained policy (deterministic) on a grid of wingmen x obstacle counts."""
    from swarmctl.policy import flown_with, load_policy, random_policy
    from swarmctl.sweep import evaluate_grid, grid, parse_counts

    if (run is None) == (policy is None):
        fail("give exactly one of --run DIR and --policy random")
    if policy is not None and policy != "random":
        fail(f"--policy must be 'random', got {policy!r}")
    check_seed(seed)
    if episodes < 1:
        fail(f"--episodes must be >= 1, got {episodes}")
    if not dt > 0 or dt > 10:
        fail(f"--dt must be in (0, 10] s, got {dt:g}")
    if scenario is not None and scenario not in SCENARIOS:
        fail(f"--scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    if workers < 0:
        fail(f"--workers must be >= 0, got {workers}")
    if shield is not None and not 0 <= shield <= 60:
        fail(f"--shield must be in [0, 60] s, got {shield:g}")
    if actor not in ACTORS:
        fail(f"--actor must be one of {', '.join(ACTORS)}, got {actor!r}")
    with user_errors():
        pol = load_policy(run, checkpoint, averaged=actor == "averaged") if run is not None else random_policy()
        if sets:
            pol = flown_with(pol, sets)
        ks = parse_counts(wingmen, "--wingmen", minimum=1) if wingmen else [pol.cfg.env.wingmen]
        ms = parse_counts(obstacles, "--obstacles", minimum=0)
        shield_on = pol.cfg.env.shield_horizon if shield is None else shield  # s; 0: off
        cells = grid(ks, ms)
        if run is not None and save:
            from swarmctl.store.evalstore import check_writable

            check_writable(run)
        pool = None
        if workers:
            from swarmctl.actors.pool import WorkerPool

            pool = WorkerPool(pol.cfg, workers)
        try:
            with console.status(f"evaluating {len(cells)} cells x {episodes} episodes") as status:
                done = []

                def on_cell(res) -> None:
                    done.append(res)
                    status.update(f"evaluating: {len(done)}/{len(cells)} cells done")

                results = evaluate_grid(pol, cells, episodes=episodes, seed=seed, dt=dt, scenario=scenario,
                                        perturb_goal=perturb_goal, shield=shield, pool=pool, on_cell=on_cell)
        finally:
            if pool is not None:
                pool.shutdown(ray_too=True)
        if run is not None and save:
            from swarmctl.store.evalstore import eval_attrs, save_eval

            name = label or (f"dt{dt:g}-{scenario or pol.cfg.env.scenario}-seed{seed}{'-perturb' if perturb_goal else ''}"
                             f"{f'-shield{shield_on:g}' if shield_on > 0 else ''}-{checkpoint}{'-live' if actor == 'live' else ''}"
                             + "".join(f"-{t.strip().removeprefix('env.').replace('=', '-')}" for t in sets or ()))
            attrs = eval_attrs(pol, checkpoint=checkpoint, dt=dt, seed=seed, episodes=episodes, scenario=scenario,
                               perturb_goal=perturb_goal, shield=shield, actor=actor, flown_with=sets or ())
            save_eval(run / "run.h5", name, results, attrs)
    summaries = [r.summary() for r in results]
    if as_json:
        typer.echo(json.dumps(summaries))
        return
    out_console().print(table_of(summaries, title=f"{pol.algo} ({pol.source}), dt {dt:g} s, seed {seed}"
                                 + (f", shield {shield_on:g} s" if shield_on > 0 else "") + (", live actor" if actor == "live" else "")
                                 + (f", flown with {'; '.join(sets)}" if sets else "")))


def table_of(summaries: list[dict], title: str) -> Table:
    """Table 4's layout: one row per (wingmen, obstacles) cell."""
    table = Table(title=title)
    for col in ("K", "M", "n", "MSR", "FKR", "FKR_L", "J_T", "J_S m", "J_C", "J_CN", "J_A", "failed"):
        table.add_column(col, justify="right")
    table.caption = ("K wingmen, M obstacles, n episodes; FKR_L: FKR by leader distance; J_T steps; failed episodes: "
                     "C leader collision, B leader out of bounds, T timeout, W a wingman late, early or lost")
    for s in summaries:
        table.add_row(
            str(s["wingmen"]), str(s["obstacles"]), str(s["episodes"]), f"{s['msr']:.1%}", f"{s['fkr']:.1%}",
            f"{s['fkr_leader_distance']:.1%}", f"{s['duration']:.1f}", f"{s['path_length']:.0f}", f"{s['energy']:.1f}",
            str(s["collisions"]), f"{s['abruptness']:.2f}", failures_text(s),
        )
    return table


def failures_text(summary: dict) -> str:
    """`C4 W6`: a cell's failed episodes by outcome, "-" when none (older stored summaries: "")."""
    if "fail_wingmen" not in summary:
        return ""
    parts = [f"{tag}{summary[key]}" for tag, key in zip("CBTW", FAIL_KEYS) if summary[key]]
    return " ".join(parts) or "-"
