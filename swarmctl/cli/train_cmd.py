"""`swarmctl train`: parse, build the config, run the trainer with a live rich display."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from swarmctl.cli.common import fail, user_errors
from swarmctl.config import ALGOS, load_config

console = Console(stderr=True)


def train(
    workers: int = typer.Option(0, "--workers", help="Rollout workers; 0 trains in this process."),
    algo: str = typer.Option("masac-ca", "--algo", help=f"One of {', '.join(ALGOS)}."),
    config_file: Optional[Path] = typer.Option(None, "--config", help="TOML config (default: the paper's values)."),
    episodes: Optional[int] = typer.Option(None, "--episodes", help="Total episodes of the run (default 800)."),
    wingmen: Optional[int] = typer.Option(None, "--wingmen", help="Number of wingmen K (default 1)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of everything random (default 0)."),
    run: Optional[Path] = typer.Option(None, "--run", help="Run directory (default runs/<algo>-<timestamp>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --run to its total."),
    overrides: List[str] = typer.Option([], "--set", help="Config override section.key=value (repeatable)."),
) -> None:
    """Train a policy (MASAC-CA by default) and record the run in run.h5."""
    from swarmctl.training import Trainer, resolve_algo, torch_threads

    if workers < 0:
        fail(f"--workers must be >= 0, got {workers}")
    if workers > 0:
        fail("--workers >= 1 (Ray rollout workers) is not available yet; use --workers 0")
    if episodes is not None and episodes <= 0:
        fail(f"--episodes must be > 0, got {episodes}")
    if algo not in ALGOS:
        fail(f"--algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    with user_errors():
        if resume:
            if run is None:
                fail("--resume needs --run DIR")
            changed = [flag for flag, value in (("--config", config_file), ("--wingmen", wingmen), ("--seed", seed)) if value is not None]
            if changed or overrides:
                fail(f"--resume continues the run's saved config; drop {', '.join(changed + ['--set'] * bool(overrides))}")
            if not (run / "run.h5").exists():
                fail(f"--resume: {run} holds no run (no run.h5)")
            trainer = Trainer.resume(run, episodes=episodes)
        else:
            sets = list(overrides)
            for key, value in (("train.episodes", episodes), ("env.wingmen", wingmen), ("train.seed", seed)):
                if value is not None:
                    sets.append(f"{key}={value}")
            cfg = resolve_algo(load_config(config_file, sets), algo)
            run = run or Path("runs") / f"{algo}-{time.strftime('%Y%m%d-%H%M%S')}"
            trainer = Trainer.create(cfg, run)
    threads = torch_threads()
    total = trainer.cfg.train.episodes
    console.print(f"training [bold]{trainer.cfg.train.algo}[/] in {run} ({trainer.n_uavs - 1} wingmen, seed {trainer.cfg.train.seed}, {threads} torch threads)")

    stop = {"requested": False}

    def on_sigint(signum, frame):  # first Ctrl-C: finish the step, checkpoint, exit
        stop["requested"] = True
        console.print("stopping: writing the final checkpoint (Ctrl-C again to abort)")
        signal.signal(signal.SIGINT, signal.default_int_handler)

    previous = signal.signal(signal.SIGINT, on_sigint)
    columns = (
        TextColumn("episode"), MofNCompleteColumn(), BarColumn(), TextColumn("{task.fields[line]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    try:
        with Progress(*columns, console=console, transient=False, refresh_per_second=4) as bar:
            task = bar.add_task("train", total=total, completed=trainer.episodes, line="")

            def on_episode(p) -> None:
                line = (
                    f"success {p.success_rate:4.0%} R {p.return_leader:.0f}/{p.return_wingmen:.0f} "
                    f"{p.updates_per_s:.0f} upd/s {p.env_steps_per_s:.0f} st/s"
                )
                bar.update(task, completed=p.episode, line=line)

            summary = trainer.run(on_episode=on_episode, should_stop=lambda: stop["requested"])
    finally:
        signal.signal(signal.SIGINT, previous)
    table = Table(title=f"run {summary.run_dir}", show_header=False)
    table.add_row("episodes", f"{summary.episodes} / {total}")
    table.add_row("success (last 100)", f"{summary.success_rate:.1%}")
    table.add_row("env steps / updates", f"{summary.env_steps} / {summary.updates}")
    split = ", ".join(f"{k} {v:.0f} s" for k, v in summary.time_split.items())
    table.add_row("wall time", f"{summary.wall_time:.0f} s ({split})")
    Console().print(table)
    if stop["requested"]:
        raise typer.Exit(130)
