"""Checkpoints `runs/<name>/checkpoints/{latest,best}.pt`: written atomically, loaded safely.

A checkpoint is a dict of tensors and plain Python values (no pickled objects), saved with
`torch.save` to a temporary file that is fsynced and renamed over the target, and read
back with `torch.load(..., weights_only=True)`. `meta` identifies the run it belongs to
(algo, number of UAVs, config), so a checkpoint from another configuration is refused.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarmctl.errors import SwarmctlError

FORMAT = "swarmctl-checkpoint-1"


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """A numpy Generator's state as plain values (weights_only-loadable)."""
    state = rng.bit_generator.state
    return {"bit_generator": state["bit_generator"], "state": {k: int(v) for k, v in state["state"].items()},
            "has_uint32": int(state["has_uint32"]), "uinteger": int(state["uinteger"])}


def set_rng_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    """Restore `rng_state` output into `rng`."""
    rng.bit_generator.state = state


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write `payload` (plus the format tag) to `path` atomically: temp file, fsync, rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        torch.save({"format": FORMAT, **payload}, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def load_checkpoint(path: Path, *, expect: dict[str, Any] | None = None) -> dict[str, Any]:
    """The checkpoint at `path`, checked: SwarmctlError if missing, corrupt, not ours, or if its
    `meta` differs from `expect` in any given key."""
    if not path.is_file():
        raise SwarmctlError(f"no checkpoint at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds for truncated or foreign files
        raise SwarmctlError(f"checkpoint {path} is corrupt or not a checkpoint ({err.__class__.__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise SwarmctlError(f"{path} is not a swarmctl checkpoint")
    meta = data.get("meta", {})
    for key, value in (expect or {}).items():
        if meta.get(key) != value:
            raise SwarmctlError(f"checkpoint {path} was made with {key}={meta.get(key)!r}, this run has {key}={value!r}")
    return data
