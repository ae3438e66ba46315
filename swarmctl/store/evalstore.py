"""Evaluation results in run.h5: `/eval/<label>/` (docs/run-format.md).

    save_eval(run_dir / "run.h5", label, results, attrs)
    evals = load_evals(run_file)       # {label: {"attrs": {...}, "cells": [summary, ...]}}

Layout: `/eval/<label>` attributes (policy, checkpoint, dt, seed, scenario, perturb_goal,
episodes, created) and a `summary_json` attribute (the list `swarmctl eval --json` prints);
one subgroup per cell `w<K>-o<M>` with the cell's summary as attributes, its episode
records as datasets (one row per episode) and, for the first few episodes, `trajectory/`
(see `swarmctl.evaluation.trace_first`). Writing goes to a temporary group that replaces
the old one only when complete.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from swarmctl.errors import SwarmctlError
from swarmctl.store.runfile import RunFile


def cell_name(wingmen: int, obstacles: int) -> str:
    """The subgroup name of a cell."""
    return f"w{wingmen}-o{obstacles}"


def check_label(label: str) -> None:
    """SwarmctlError unless `label` can name an evaluation (non-empty, no '/', no leading '.')."""
    if not label or "/" in label or label.startswith("."):
        raise SwarmctlError(f"--label {label!r}: must be a non-empty name without '/'")


def check_writable(run_dir: Path) -> None:
    """Fail (SwarmctlError) before any work if run_dir's run.h5 cannot take results (missing,
    damaged, locked, read-only)."""
    RunFile.open(run_dir / "run.h5", mode="r+").close()


def eval_attrs(policy, *, checkpoint: str, dt: float, seed: int, episodes: int, scenario: str | None = None,
               perturb_goal: bool = False, shield: float | None = None, actor: str = "averaged",
               flown_with: tuple[str, ...] | list[str] = ()) -> dict[str, Any]:
    """The attributes `/eval/<label>` records about an evaluation of `policy` (a
    `swarmctl.policy.LoadedPolicy`): dt in s, the evaluation seed, episodes per cell, the
    geofence shield's look-ahead in s (0: off; None: the run's), its margin in m, the roles it
    flies, which actor flew ("averaged" or "live", `swarmctl eval --actor`) and, where given,
    the env overrides it was flown with (`flown_with`, `swarmctl.policy.flown_with`)."""
    env = policy.cfg.env
    return {"policy": policy.algo, "checkpoint": checkpoint, "source": policy.source, "dt": dt, "seed": seed,
            "scenario": scenario or env.scenario, "perturb_goal": perturb_goal, "episodes": episodes,
            "episodes_trained": policy.episodes_trained,
            "shield_horizon": float(env.shield_horizon if shield is None else shield), "shield_margin": float(env.shield_margin),
            "shield_roles": env.shield_roles, "actor": actor} | ({"flown_with": "; ".join(t.strip() for t in flown_with)} if flown_with else {})


def save_eval(path: Path, label: str, results: list, attrs: dict[str, Any]) -> None:
    """Write (or replace) `/eval/<label>` of the run file at `path`."""
    from swarmctl.sweep import records_columns

    check_label(label)
    run = RunFile.open(path, mode="r+")
    try:
        group = run.f.require_group("eval")
        tmp = f".tmp-{label}"
        if tmp in group:
            del group[tmp]
        g = group.create_group(tmp)
        for key, value in {**attrs, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}.items():
            g.attrs[key] = value
        g.attrs["summary_json"] = json.dumps([r.summary() for r in results])
        for r in results:
            c = g.create_group(cell_name(r.wingmen, r.obstacles))
            for key, value in r.summary().items():
                c.attrs[key] = value
            for name, col in records_columns(r.records).items():
                write_dataset(c, name, col)
            trace = r.trace
            if trace is not None:
                t = c.create_group("trajectory")
                for name, arr in trace.items():
                    write_dataset(t, name, as_trajectory(arr))
        run.f.flush()
        if label in group:
            del group[label]
        group.move(tmp, label)
        run.f.flush()
    finally:
        run.close()


def as_trajectory(data) -> np.ndarray:
    """`data` as stored under `trajectory/`: float64 arrays as float32 (positions to about a
    millimetre over the scenario's kilometres; traces are for plots), scalars (`dt`) and
    everything else as is."""
    data = np.asarray(data)
    return data.astype(np.float32) if data.dtype == np.float64 and data.ndim else data


def write_dataset(group: h5py.Group, name: str, data) -> h5py.Dataset:
    """`group[name] = data`, gzip-compressed (level 6, shuffled) unless tiny: how evaluations
    and reference copies (`swarmctl.store.reference`) store their datasets."""
    data = np.asarray(data)
    opts = {"compression": "gzip", "compression_opts": 6, "shuffle": True} if data.ndim and data.size > 16 else {}
    return group.create_dataset(name, data=data, **opts)


def load_evals(f: h5py.File) -> dict[str, dict]:
    """Every stored evaluation of an open run file: {label: {"attrs": ..., "cells": [summary]}}."""
    out = {}
    for label, g in f.get("eval", {}).items():
        if label.startswith(".tmp-") or "summary_json" not in g.attrs:
            continue  # an interrupted write
        attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in g.attrs.items() if k != "summary_json"}
        out[label] = {"attrs": attrs, "cells": [_with_failures(c, g) for c in json.loads(g.attrs["summary_json"])]}
    return out


def _with_failures(cell: dict, g: h5py.Group) -> dict:
    """A stored cell summary with the failure counts (`fail_*`, `wingmen_lost`) that summaries
    written before session 21 lack, counted from the cell's `outcome` and `wingmen_lost` records."""
    from swarmctl.sweep import failure_counts

    name = cell_name(cell["wingmen"], cell["obstacles"])
    if "fail_wingmen" in cell or name not in g or "outcome" not in g[name] or "wingmen_lost" not in g[name]:
        return cell
    return {**cell, **failure_counts(g[name]["outcome"][...], g[name]["wingmen_lost"][...])}
