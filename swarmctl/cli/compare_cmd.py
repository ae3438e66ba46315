"""`swarmctl compare`: Table 4 for several runs side by side, from their stored evaluations."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer
from rich.table import Table

from swarmctl.cli.common import out_console, user_errors
from swarmctl.errors import SwarmctlError

METRICS = (("msr", "MSR", "{:.1%}"), ("fkr", "FKR", "{:.1%}"), ("duration", "J_T", "{:.1f}"), ("path_length", "J_S m", "{:.0f}"),
           ("energy", "J_C", "{:.1f}"), ("collisions", "J_CN", "{}"), ("abruptness", "J_A", "{:.2f}"))


def compare(
    runs: List[Path] = typer.Argument(..., help="Run folders (or run.h5 files) with stored evaluations."),
    label: Optional[str] = typer.Option(None, "--label", help="Evaluation to compare (default: each run's newest)."),
    as_json: bool = typer.Option(False, "--json", help="Print {run: [cells]} as JSON."),
) -> None:
    """Compare runs' evaluations: one row per (wingmen, obstacles) cell, runs side by side
    (--json: a list of {run, algo, label, cells})."""
    from swarmctl.report import run_file_path
    from swarmctl.store.evalstore import load_evals
    from swarmctl.store.runfile import read_run

    entries: list[dict] = []
    with user_errors():
        for path in runs:
            evals, algo = read_run(run_file_path(path), lambda run: (load_evals(run.f), run.algo))
            if not evals:
                raise SwarmctlError(f"{path} has no stored evaluation (run `swarmctl eval --run {path}` first)")
            name = label or max(evals, key=lambda k: str(evals[k]["attrs"].get("created", "")))
            if name not in evals:
                raise SwarmctlError(f"{path} has no evaluation {name!r} (has: {', '.join(sorted(evals))})")
            entries.append({"run": str(path), "algo": algo, "label": name, "cells": evals[name]["cells"]})
    if as_json:
        typer.echo(json.dumps(entries))
        return
    table = Table(title="Table 4: " + "; ".join(f"[{i}] {e['run']} ({e['algo']}, {e['label']})" for i, e in enumerate(entries)))
    table.add_column("K/M", justify="right")
    table.add_column("run", justify="left")
    for _, head, _ in METRICS:
        table.add_column(head, justify="right")
    cells = sorted({(c["wingmen"], c["obstacles"]) for e in entries for c in e["cells"]})
    by_cell = [{(c["wingmen"], c["obstacles"]): c for c in e["cells"]} for e in entries]
    for k, m in cells:  # one row per cell and run, the runs of a cell together (fits 80 columns)
        for i, e in enumerate(entries):
            c = by_cell[i].get((k, m))
            metrics = ["-" if c is None else fmt.format(c[key]) for key, _, fmt in METRICS]
            table.add_row(f"{k}/{m}" if i == 0 else "", f"[{i}] {e['algo']}", *metrics, end_section=i == len(entries) - 1)
    out_console().print(table)
