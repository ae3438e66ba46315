"""The `swarmctl` command line: thin typer commands that parse, call the library and render."""

from __future__ import annotations

import typer

from swarmctl import __version__
from swarmctl.cli import compare_cmd, config_cmd, eval_cmd, export_cmd, inspect_cmd, pick_cmd, plot_cmd, train_cmd

app = typer.Typer(
    name="swarmctl",
    help="Train and evaluate cooperative path-planning policies (MASAC-CA) for UAV swarms.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("train")(train_cmd.train)
app.command("eval")(eval_cmd.eval_)
app.command("export")(export_cmd.export)
app.command("inspect")(inspect_cmd.inspect)
app.command("plot")(plot_cmd.plot)
app.command("compare")(compare_cmd.compare)
app.command("pick")(pick_cmd.pick)
app.command("config")(config_cmd.config)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"swarmctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Show the version and exit."),
) -> None:
    """Train and evaluate cooperative path-planning policies (MASAC-CA) for UAV swarms."""


def main() -> None:
    """Console-script entry point."""
    app()
