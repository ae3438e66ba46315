"""`swarmctl config`: validate a configuration and print it resolved, as TOML."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from swarmctl.cli.common import user_errors
from swarmctl.config import load_config, to_toml


def config(
    config_file: Optional[Path] = typer.Option(None, "--config", help="TOML file (defaults: the paper's values)."),
    overrides: List[str] = typer.Option([], "--set", help="Override, e.g. --set env.dt=0.1 (repeatable)."),
) -> None:
    """Validate a configuration and print the resolved result as TOML."""
    with user_errors():
        cfg = load_config(config_file, overrides)
    typer.echo(to_toml(cfg), nl=False)
