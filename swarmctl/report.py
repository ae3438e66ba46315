"""What `swarmctl inspect` shows of a run, gathered as plain data (JSON-ready).

    info = inspect_run(Path("runs/masac-ca-1"), bins=10)     # or the run.h5 path itself

The file is opened read-only without locking, so a run that is still being written (or
whose writer was killed) can be inspected; rows are read up to the shortest dataset.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from swarmctl.config import SAC_ALGOS, config_from_dict
from swarmctl.errors import SwarmctlError
from swarmctl.policy import snapshots
from swarmctl.store.evalstore import load_evals
from swarmctl.store.runfile import RunFile, read_group, read_run


def run_file_path(path: Path) -> Path:
    """run.h5 of a run folder, or `path` itself if it is a file."""
    if path.is_dir():
        return path / "run.h5"
    if not path.exists():
        raise SwarmctlError(f"{path} does not exist")
    return path


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _binned(eps: dict, learner: dict, n: int, bins: int) -> list[dict]:
    edges = np.linspace(0, n, min(bins, n) + 1).astype(int) if n else np.array([0])
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi <= lo:
            continue
        sl = slice(lo, hi)
        row = {"episodes": [int(lo), int(hi) - 1], "success": float(eps["success"][sl].mean()),
               "return_leader": float(eps["return_leader"][sl].mean()), "return_wingmen": float(eps["return_wingmen"][sl].mean()),
               "steps": float(eps["steps"][sl].mean())}
        for key in ("alpha", "qf_loss", "actor_loss", "critic_loss"):
            if key in learner and len(learner[key]) >= hi:
                vals = learner[key][sl]
                with np.errstate(all="ignore"):
                    row[key] = [_finite(v) for v in np.nanmean(vals, axis=0)] if np.isfinite(vals).any() else None
        rows.append(row)
    return rows


def inspect_run(path: Path, *, bins: int = 10) -> dict:
    """Config summary, binned training progress, checkpoints, replay, restarts and evaluations."""
    h5 = run_file_path(path)
    info = read_run(h5, lambda run: _gather(run, h5, bins))
    info["checkpoints"] = _checkpoints(h5.parent / "checkpoints")
    info["snapshots"] = snapshots(h5.parent)
    return info


def _gather(run: RunFile, h5: Path, bins: int) -> dict:
    f = run.f
    try:
        cfg = config_from_dict(tomllib.loads(run.config_toml))
    except (tomllib.TOMLDecodeError, SwarmctlError) as err:
        raise SwarmctlError(f"{h5}: the stored config is not valid ({err})") from None
    eps = read_group(f["episodes"]) if "episodes" in f else {}
    learner = read_group(f["learner"]) if "learner" in f else {}
    n = min((len(v) for v in eps.values()), default=0)
    eps = {k: v[:n] for k, v in eps.items()}
    counters = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f["counters"].attrs.items()} if "counters" in f else {}
    replay = dict(f["replay"].attrs) if "replay" in f else {}
    restarts = []
    if "restarts" in f:
        r = f["restarts"]
        for i in range(len(r["worker"])):
            restarts.append({"worker": int(r["worker"][i]), "episode": int(r["episode"][i]),
                             "reason": bytes(r["reason"][i]).decode(errors="replace")})
    evals = load_evals(f)
    info = {
        "path": str(h5), "format": str(f.attrs.get("format")), "swarmctl_version": str(f.attrs.get("swarmctl_version")),
        "created": str(f.attrs.get("created")), "algo": run.algo,
        "flown_with": str(f.attrs["flown_with"]) if "flown_with" in f.attrs else None,  # a reference flown under other env settings
        "config": {"wingmen": cfg.env.wingmen, "obstacles": cfg.env.obstacles, "obstacles_max": cfg.env.obstacles_max, "dt": cfg.env.dt, "scenario": cfg.env.scenario,
                   "reward": cfg.env.reward, "episodes_target": cfg.train.episodes, "seed": cfg.train.seed,
                   "updates_per_step": cfg.train.updates_per_step, "batch_size": cfg.sac.batch_size, "gamma": cfg.sac.gamma,
                   "n_step": cfg.sac.n_step, "observation": cfg.env.observation, "policy_avg_tau": cfg.sac.policy_avg_tau if run.algo in SAC_ALGOS else 0.0,
                   "critic_norm": cfg.sac.critic_norm and run.algo != "random"},
        "progress": {"episodes": n, "success_last_100": float(eps["success"][-100:].mean()) if n else None,
                     **_progress_counts(eps, counters, n), "bins": _binned(eps, learner, n, bins) if n else []},
        "counters": counters,
        "replay": {"capacity": int(replay.get("capacity", 0)), "size": int(replay.get("size", 0)),
                   "committed": int(replay.get("committed", 0))} if replay else None,
        "fragments": int(len(f["fragments/worker"])) if "fragments" in f else 0,
        "restarts": restarts,
        "evals": evals,
    }
    return info


def _progress_counts(eps: dict, counters: dict, n: int) -> dict:
    """env_steps, updates and wall_time_s (s) of the run: its `/counters` when they were written
    after its last episode (a learner goes on updating until the final checkpoint, so they can
    be ahead of the last episode record), else the last episode record's."""
    if n and counters.get("episodes") == n and all(k in counters for k in ("env_steps", "updates", "wall_time")):
        return {"env_steps": int(counters["env_steps"]), "updates": int(counters["updates"]), "wall_time_s": float(counters["wall_time"])}
    return {"env_steps": int(eps["env_steps"][-1]) if n else 0, "updates": int(eps["updates"][-1]) if n else 0,
            "wall_time_s": float(eps["wall_time"][-1]) if n else 0.0}


def _checkpoints(folder: Path) -> list[dict]:
    from swarmctl.store.checkpoints import load_checkpoint

    out = []
    for name in ("latest", "best"):
        p = folder / f"{name}.pt"
        if not p.is_file():
            continue
        entry = {"name": name, "bytes": p.stat().st_size}
        try:
            c = load_checkpoint(p)["counters"]
            entry.update(episodes=int(c["episodes"]), updates=int(c["updates"]), ok=True)
        except SwarmctlError as err:
            entry.update(ok=False, error=str(err))
        out.append(entry)
    return out
