"""`swarmctl plot`: training curves, trajectories, coordination and sweep figures as PNG."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console

from swarmctl.cli.common import fail, user_errors


def plot(
    paths: List[Path] = typer.Argument(..., help="Run folders (or run.h5 files); several for curves and sweeps."),
    kind: str = typer.Option("curves", "--kind", help="curves, trajectory, coordination or sweep."),
    out: Path = typer.Option(..., "--out", help="The PNG file to write."),
    label: Optional[str] = typer.Option(None, "--label", help="Which stored evaluation (default: the newest)."),
    cell: Optional[str] = typer.Option(None, "--cell", help="Evaluation cell, e.g. w1-o3 (default: the first)."),
    episode: int = typer.Option(0, "--episode", help="Traced episode of the cell (0-2)."),
    window: int = typer.Option(20, "--window", help="Episodes in the moving average of the curves."),
) -> None:
    """Render one of the paper's figures from stored runs and evaluations."""
    from swarmctl import plots

    if kind not in plots.KINDS:
        fail(f"--kind must be one of {', '.join(plots.KINDS)}, got {kind!r}")
    if window < 1:
        fail(f"--window must be >= 1, got {window}")
    if kind in ("trajectory", "coordination") and len(paths) != 1:
        fail(f"--kind {kind} takes one run, got {len(paths)}")
    if out.suffix.lower() != ".png":
        fail(f"--out must be a .png file, got {out}")
    with user_errors():
        if kind == "curves":
            fig = plots.plot_curves(paths, window=window)
        elif kind == "sweep":
            fig = plots.plot_sweep(paths, label=label)
        else:
            fn = plots.plot_trajectory if kind == "trajectory" else plots.plot_coordination
            fig = fn(paths[0], label=label, cell=cell, episode=episode)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(out, dpi=120)
        except OSError as err:
            fail(f"--out {out}: cannot write there ({err.strerror or err})")
    Console(stderr=True).print(f"wrote {out}")
