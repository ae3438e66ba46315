"""Small, shippable copies of runs (`runs/reference/<algo>/`): run.h5 without its replay and a
policy-only checkpoint (the actors' weights, no critics or optimiser state).

    write_reference(Path("runs/repro/masac-ca-s2"), Path("runs/reference/masac-ca"))
    before, after = compact(Path("runs/reference/masac-ca/run.h5"))  # after evaluating the copy

`swarmctl eval`, `inspect`, `plot`, `compare` and `export` work on the copy; `train --resume`
refuses it (there is nothing to resume from).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np
import torch

from swarmctl.errors import SwarmctlError
from swarmctl.store.checkpoints import load_checkpoint, save_checkpoint


def write_reference(run_dir: Path, out: Path, *, which: str = "latest", flown_with: Sequence[str] = ()) -> None:
    """Copy run `run_dir` to `out` (replaced): run.h5 minus `/replay`, config.toml, and
    checkpoints/latest.pt holding only meta, counters and the actors' weights.

    `flown_with`: `env.key=value` overrides (as `--set`) under which the copy is flown, e.g.
    `env.plan_saturate=true` (session 40): the copy's config (checkpoint, run.h5, config.toml)
    carries them, run.h5 keeps the trained config as attribute `trained_config_toml` and the
    overrides as `flown_with`, and the run's stored evaluations (flown without them) are left
    out. Only `env.*` keys that keep the observation's width; SwarmctlError otherwise."""
    from swarmctl.configfile import to_toml
    from swarmctl.policy import flown_with as fly
    from swarmctl.policy import load_policy

    policy = load_policy(run_dir, which)
    ck = load_checkpoint(run_dir / "checkpoints" / f"{which}.pt")
    meta, trained = dict(ck["meta"]), str(ck["meta"]["config_toml"])
    if flown_with:
        meta["config_toml"] = to_toml(fly(policy, list(flown_with)).cfg)
    if out.exists():
        shutil.rmtree(out)
    (out / "checkpoints").mkdir(parents=True)
    extra = {"config_toml": meta["config_toml"], "trained_config_toml": trained, "flown_with": "; ".join(flown_with)} if flown_with else {}
    _copy_run_file(run_dir / "run.h5", out / "run.h5", skip=("replay", "eval") if flown_with else ("replay",), attrs=extra)
    if flown_with:
        (out / "config.toml").write_text(meta["config_toml"])
    elif (run_dir / "config.toml").exists():
        shutil.copy2(run_dir / "config.toml", out / "config.toml")
    save_policy_only(out / "checkpoints" / "latest.pt", meta, ck["counters"], policy.policy_state() or {})


def compact(path: Path) -> tuple[int, int]:
    """Re-store the run file at `path` in place, as reference copies are written (datasets
    gzip-compressed, evaluation trajectories float32, HDF5's compact "latest" format): a run
    file that `swarmctl eval` added evaluations to holds their space several times over (HDF5
    keeps what the temporary groups used). Written to a temporary file that replaces `path`
    only when complete. Returns the sizes before and after, bytes. SwarmctlError if `path` is
    not a readable swarmctl run file."""
    from swarmctl.store.runfile import RunFile

    RunFile.open(path).close()  # a swarmctl run, readable
    tmp = path.with_name(f".{path.name}.compact")
    try:
        _copy_run_file(path, tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        before = path.stat().st_size
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return before, path.stat().st_size


def save_policy_only(path: Path, meta: dict, counters: dict, state: dict[str, np.ndarray]) -> None:
    """Write a policy-only checkpoint to `path` (atomically): `meta` marked `policy_only`,
    `counters` (at least `episodes` and `updates`) and the actors' weights `state` (the
    learner's `policy_state()`: name -> float32 array). `load_policy` flies it."""
    payload = {
        "meta": {**meta, "policy_only": True},
        "counters": counters,
        "learner": {},
        "policy": {k: torch.from_numpy(v) for k, v in state.items()},
    }
    save_checkpoint(path, payload)


def _copy_run_file(src_path: Path, dst_path: Path, *, skip: tuple[str, ...] = (), attrs: dict | None = None) -> None:
    """Write run file `src_path` anew at `dst_path`: its attributes (then `attrs` over them) and
    every top-level group but `skip`, compressed (`_copy_compressed`). libver "latest": compact
    object headers, half the file of the default format (HDF5 >= 1.10 reads it)."""
    with h5py.File(src_path, "r") as src, h5py.File(dst_path, "w", libver="latest") as dst:
        for key, value in {**src.attrs, **(attrs or {})}.items():
            dst.attrs[key] = value
        for name in src:
            if name not in skip:
                _copy_compressed(src[name], dst.create_group(name))


def _copy_compressed(src: h5py.Group, dst: h5py.Group) -> None:
    """Copy group `src` into `dst` recursively, attributes included, datasets gzip-compressed
    (evaluation trajectories as float32, as `save_eval` writes them)."""
    from swarmctl.store.evalstore import as_trajectory, write_dataset

    for key, value in src.attrs.items():
        dst.attrs[key] = value
    for name, item in src.items():
        if isinstance(item, h5py.Group):
            _copy_compressed(item, dst.create_group(name))
        else:
            ds = write_dataset(dst, name, as_trajectory(item[...]) if src.name.endswith("/trajectory") else item[...])
            for key, value in item.attrs.items():
                ds.attrs[key] = value


def refuse_policy_only(ck: dict, path: Path) -> None:
    """SwarmctlError if checkpoint `ck` (from `path`) is a policy-only reference copy."""
    if ck.get("meta", {}).get("policy_only"):
        raise SwarmctlError(f"{path} is a policy-only reference checkpoint: it can be evaluated and exported, not resumed")
