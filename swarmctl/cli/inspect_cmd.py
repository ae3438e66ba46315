"""`swarmctl inspect`: a run's config, training progress, checkpoints, replay and evaluations."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from swarmctl.cli.common import fail, out_console, user_errors


def inspect(
    path: Path = typer.Argument(..., help="A run folder or its run.h5."),
    bins: int = typer.Option(10, "--bins", help="Episode bins in the progress table."),
    as_json: bool = typer.Option(False, "--json", help="Print everything as one JSON object."),
) -> None:
    """Show a run (also one still being written, or whose writer was killed)."""
    from swarmctl.report import inspect_run

    if bins < 1:
        fail(f"--bins must be >= 1, got {bins}")
    with user_errors():
        for attempt in range(3):  # a live writer may be between two appends
            try:
                info = inspect_run(path, bins=bins)
                break
            except (OSError, KeyError, ValueError) as err:
                if attempt == 2:
                    fail(f"{path}: cannot read the run ({type(err).__name__}: {err})")
                time.sleep(0.3)
    if as_json:
        typer.echo(json.dumps(info))
        return
    render(info, out_console())


def render(info: dict, console: Console) -> None:
    """The rich tables of `inspect_run` output."""
    c, p = info["config"], info["progress"]
    head = Table(title=f"{info['path']}", show_header=False)
    head.add_row("algo", f"{info['algo']} (reward {c['reward']})")
    zones = f"{c['obstacles']}..{c['obstacles_max']}" if c.get("obstacles_max") else c["obstacles"]
    head.add_row("swarm", f"1 leader + {c['wingmen']} wingmen, {zones} obstacles, {c['scenario']} scenario, {c['observation']} observation, dt {c['dt']:g} s")
    head.add_row("schedule", f"{c['episodes_target']} episodes, seed {c['seed']}, {c['updates_per_step']:g} updates/step, batch {c['batch_size']}, gamma {c['gamma']:g}, {c['n_step']}-step targets"
                 + (", layer-normalised critics" if c.get("critic_norm") else "")
                 + (f", averaged actor (tau {c['policy_avg_tau']:g})" if c["policy_avg_tau"] > 0 else ""))
    last = "-" if p["success_last_100"] is None else f"{p['success_last_100']:.1%}"
    head.add_row("progress", f"{p['episodes']} episodes, success (last 100) {last}, {p['env_steps']} env steps, {p['updates']} updates, {p['wall_time_s']:.0f} s")
    r = info["replay"]
    if r:
        head.add_row("replay", f"{r['size']} / {r['capacity']} ({r['size'] / max(r['capacity'], 1):.0%}), {r['committed']} committed")
    if info["fragments"]:
        head.add_row("workers", f"{info['fragments']} fragments, {len(info['restarts'])} restarts")
    head.add_row("created", f"{info['created']} by swarmctl {info['swarmctl_version']}")
    if info.get("flown_with"):
        head.add_row("flown with", f"{info['flown_with']} (trained without; the trained config is run.h5's trained_config_toml)")
    console.print(head)
    if p["bins"]:
        t = Table(title="training progress")
        for col in ("episodes", "success", "R leader", "R wingmen", "steps", "alpha L/W", "Q loss L/W"):
            t.add_column(col, justify="right")
        for b in p["bins"]:
            pair = lambda v: "-" if not v else "/".join("-" if x is None else f"{x:.3g}" for x in v)  # noqa: E731
            t.add_row(f"{b['episodes'][0]}-{b['episodes'][1]}", f"{b['success']:.0%}", f"{b['return_leader']:.0f}",
                      f"{b['return_wingmen']:.0f}", f"{b['steps']:.0f}", pair(b.get("alpha")), pair(b.get("qf_loss") or b.get("critic_loss")))
        console.print(t)
    if info["checkpoints"]:
        t = Table(title="checkpoints")
        for col in ("name", "episodes", "updates", "size"):
            t.add_column(col)
        for ck in info["checkpoints"]:
            if ck["ok"]:
                t.add_row(ck["name"], str(ck["episodes"]), str(ck["updates"]), f"{ck['bytes'] / 1e6:.1f} MB")
            else:
                t.add_row(ck["name"], "damaged", ck["error"], f"{ck['bytes'] / 1e6:.1f} MB")
        console.print(t)
    snaps = info.get("snapshots") or []
    if snaps:
        console.print(f"policy snapshots: {len(snaps)}, ep{snaps[0]} .. ep{snaps[-1]} (swarmctl eval --checkpoint ep<N>)")
    for rs in info["restarts"]:
        console.print(f"restart: worker {rs['worker']} at episode {rs['episode']}: {rs['reason']}")
    for label, ev in info["evals"].items():
        from swarmctl.cli.eval_cmd import table_of

        a = ev["attrs"]
        shield = float(a.get("shield_horizon", 0.0))  # evaluations stored before the shield had none
        console.print(table_of(ev["cells"], title=f"eval {label}: {a.get('checkpoint')}, dt {a.get('dt')}, seed {a.get('seed')}"
                               + (f", shield {shield:g} s" if shield > 0 else "")
                               + (", goal perturbed" if a.get("perturb_goal") else "")))
