"""`swarmctl train`: parse, build the config, run the trainer with a live rich display."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console, Group
from rich.live import Live
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

from swarmctl.cli.common import fail, out_console, user_errors
from swarmctl.config import ALGOS, SAC_ALGOS, load_config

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
    address: Optional[str] = typer.Option(None, "--address", help="Join a Ray cluster: auto, host:port or ray://host:port."),
    cpus_per_worker: Optional[float] = typer.Option(None, "--cpus-per-worker", help="Ray CPUs per worker (default 1)."),
) -> None:
    """Train a policy (MASAC-CA by default) and record the run in run.h5."""
    from swarmctl.learner.nets import native_bf16
    from swarmctl.training import Trainer, resolve_algo, torch_threads

    if workers < 0:
        fail(f"--workers must be >= 0, got {workers}")
    if cpus_per_worker is not None and not cpus_per_worker > 0:
        fail(f"--cpus-per-worker must be > 0, got {cpus_per_worker:g}")
    if workers == 0 and (address is not None or cpus_per_worker is not None):
        fail("--address and --cpus-per-worker need Ray workers (--workers >= 1)")
    if episodes is not None and episodes <= 0:
        fail(f"--episodes must be > 0, got {episodes}")
    if algo not in ALGOS:
        fail(f"--algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    with user_errors():
        if resume:
            if run is None:
                fail("--resume needs --run DIR")
            given = (("--config", config_file), ("--wingmen", wingmen), ("--seed", seed), ("--cpus-per-worker", cpus_per_worker))
            changed = [flag for flag, value in given if value is not None]
            if changed or overrides:
                fail(f"--resume continues the run's saved config; drop {', '.join(changed + ['--set'] * bool(overrides))}")
            if not (run / "run.h5").exists():
                fail(f"--resume: {run} holds no run (no run.h5)")
            ray_time = _start_ray(address, workers, cpus_per_worker or 1.0)
            trainer = Trainer.resume(run, episodes=episodes)
        else:
            sets = list(overrides)
            given = (("train.episodes", episodes), ("env.wingmen", wingmen), ("train.seed", seed),
                     ("distributed.cpus_per_worker", cpus_per_worker))
            sets += [f"{key}={value}" for key, value in given if value is not None]
            cfg = resolve_algo(load_config(config_file, sets), algo)
            ray_time = _start_ray(address, workers, cfg.distributed.cpus_per_worker)
            run = run or Path("runs") / f"{algo}-{time.strftime('%Y%m%d-%H%M%S')}"
            trainer = Trainer.create(cfg, run)
        pool = _make_pool(trainer, workers, address)
    threads = torch_threads()
    total = trainer.cfg.train.episodes
    via = {"shm": "shared memory", "ray": "Ray objects", "mixed": "shared memory and Ray objects"}
    where = "in this process" if pool is None else (
        f"with {workers} Ray workers (Ray up in {ray_time + pool.spawn_time:.1f} s; fragments through {via[pool.transport]})")
    console.print(
        f"training [bold]{trainer.cfg.train.algo}[/] in {run} ({trainer.n_uavs - 1} wingmen, seed {trainer.cfg.train.seed}, "
        f"{threads} torch threads) {where}"
    )
    if trainer.cfg.train.algo in SAC_ALGOS and trainer.cfg.sac.backward == "compiled":
        console.print("sac.backward = compiled: the first update compiles it (torch.compile, about 30 s; seconds once cached)")
    if trainer.cfg.train.algo in SAC_ALGOS and trainer.cfg.sac.bf16 and not native_bf16():
        console.print("[yellow]sac.bf16 = true, but this CPU has no native bfloat16 (AVX512-BF16 or AMX): its products are "
                      "emulated and updates run 20-30x slower; --set sac.bf16=false trains in float32[/]")

    stop = {"requested": False}

    def on_sigint(signum, frame):  # first Ctrl-C: finish the step, checkpoint, exit
        stop["requested"] = True
        console.print("stopping: writing the final checkpoint (Ctrl-C again to abort)")
        signal.signal(signal.SIGINT, signal.default_int_handler)

    previous = signal.signal(signal.SIGINT, on_sigint)
    columns = (
        TextColumn("episode"), MofNCompleteColumn(), BarColumn(bar_width=24), TextColumn("{task.fields[line]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    bar = Progress(*columns, console=console, auto_refresh=False)
    task = bar.add_task("train", total=total, completed=trainer.episodes, line="")
    status = Text("")

    def on_episode(p) -> None:
        line = f"success {p.success_rate:4.0%} R {p.return_leader:.0f}/{p.return_wingmen:.0f} {p.updates_per_s:.0f} upd/s"
        bar.update(task, completed=p.episode, line=line)
        text = f"  {p.env_steps_per_s:.0f} env st/s · replay {p.replay_fill:.0%}"
        if pool is not None:
            rates = " ".join(f"{r:.0f}" for r in p.worker_steps_per_s)
            text += f" · workers {rates} st/s · lag {p.policy_lag:.1f} (v{p.weight_version}) · restarts {p.restarts}"
        status.plain = text
        if not console.is_terminal and (p.episode % 50 == 0 or p.episode >= total):  # logs: a plain line now and then
            console.print(f"episode {p.episode}/{total} {line}{text}", markup=False, highlight=False)

    try:
        with Live(Group(bar, status), console=console, refresh_per_second=4, transient=False):
            summary = trainer.run(on_episode=on_episode, should_stop=lambda: stop["requested"], pool=pool)
    finally:
        signal.signal(signal.SIGINT, previous)
        if pool is not None:
            pool.shutdown(ray_too=True)
    table = Table(title=f"run {summary.run_dir}", show_header=False)
    table.add_row("episodes", f"{summary.episodes} / {total}")
    table.add_row("success (last 100)", f"{summary.success_rate:.1%}")
    table.add_row("env steps / updates", f"{summary.env_steps} / {summary.updates}")
    split = ", ".join(f"{k} {v:.0f} s" for k, v in summary.time_split.items())
    table.add_row("wall time", f"{summary.wall_time:.0f} s ({split})")
    out_console().print(table)
    if stop["requested"]:
        raise typer.Exit(130)


def _start_ray(address: Optional[str], workers: int, cpus_per_worker: float) -> float:
    """Start or join Ray before the run is touched, so a bad --address changes nothing."""
    if workers == 0:
        return 0.0
    from swarmctl.actors.cluster import start_ray

    return start_ray(address, workers, cpus_per_worker)


def _make_pool(trainer, workers: int, address: Optional[str]):
    """The Ray worker pool for `trainer`'s config (None for --workers 0); on failure closes the
    run, and removes it when this command made it (`Trainer.discard`)."""
    if workers == 0:
        return None
    from swarmctl.actors.pool import WorkerPool

    try:
        return WorkerPool(trainer.cfg, workers, address=address, stream=trainer.episodes)
    except BaseException:
        trainer.discard()
        import ray

        ray.shutdown()
        raise
