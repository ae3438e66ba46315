"""Helpers shared by the commands: one-line errors with exit code 2."""

from __future__ import annotations

import contextlib
from typing import Iterator

import typer
from rich.console import Console

from swarmctl.errors import SwarmctlError

err_console = Console(stderr=True, highlight=False, soft_wrap=True)


def out_console() -> Console:
    """The console for a command's tables on stdout: the terminal's width, or at least 100
    columns when piped or captured (rich would squeeze wide tables into 80 and wrap them)."""
    out = Console()
    return out if out.is_terminal else Console(width=max(out.width, 100))


def fail(message: str) -> None:
    """Print `error: message` on one line to stderr and exit with code 2."""
    err_console.print(f"error: {message}", markup=False)
    raise typer.Exit(2)


def check_seed(seed: int, flag: str = "--seed") -> None:
    """Fail (one line, exit 2) unless `seed` is in 0 .. 2^63 - 1 (`swarmctl.config.MAX_SEED`)."""
    from swarmctl.config import MAX_SEED

    if not 0 <= seed <= MAX_SEED:
        fail(f"{flag} must be in [0, {MAX_SEED}], got {seed}")


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn SwarmctlError (bad config, scenario, run file...) into a one-line error, exit 2."""
    try:
        yield
    except SwarmctlError as err:
        fail(str(err))
