"""`swarmctl export`: the leader and wingman actors as standalone, self-verified model files."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from swarmctl.cli.common import out_console, user_errors


def export(
    run: Path = typer.Option(..., "--run", help="Run folder whose policy to export."),
    fmt: str = typer.Option("onnx", "--format", help="onnx, torchscript or safetensors."),
    out: Path = typer.Option(..., "--out", help="Folder for leader.*, wingman.* and policy.json."),
    checkpoint: str = typer.Option("latest", "--checkpoint", help="latest, best, or a snapshot ep<N> (train.snapshot_every)."),
) -> None:
    """Export the deterministic actors (obs [batch, D] -> action [batch, 2] in [-1, 1]; D in policy.json)."""
    from swarmctl.export import FORMATS, TOLERANCE, export_policy
    from swarmctl.policy import load_policy

    with user_errors():
        if fmt not in FORMATS:  # before loading anything
            from swarmctl.errors import SwarmctlError

            raise SwarmctlError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        policy = load_policy(run, checkpoint)
        files = export_policy(policy, fmt, out)
    table = Table(title=f"exported {fmt} from {run} ({checkpoint}); verified within {TOLERANCE:g}", show_header=False)
    for role, path in files.items():
        table.add_row(role, str(path), f"{path.stat().st_size / 1024:.0f} KiB")
    out_console().print(table)
    env = policy.cfg.env
    if env.shield_horizon > 0:  # the actors alone are not the trained system
        out_console().print(f"[yellow]note:[/] trained behind the geofence shield ({env.shield_horizon:g} s, "
                            f"{env.shield_margin:g} m): fly these actors behind swarmctl.env.shield; on their own "
                            "they fly into zones (policy.json: shield)")
