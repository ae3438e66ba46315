"""A trained policy loaded from a run directory, for evaluation and export.

    policy = load_policy(Path("runs/masac-ca-1"), which="latest")
    actions = policy.act(obs)          # obs (n, N, D) float32 -> (n, N, 2) in [-1, 1], deterministic

Any number of wingmen works: column 0 of the UAV axis is the leader, the rest share the
wingman actor.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmctl.config import Config, config_from_dict
from swarmctl.errors import SwarmctlError

CHECKPOINTS = ("latest", "best")


@dataclass
class LoadedPolicy:
    """The run's config, its learner (None for the random policy) and where it came from."""

    cfg: Config
    learner: object | None
    source: str  # the checkpoint file, or "random"
    episodes_trained: int

    @property
    def algo(self) -> str:
        """The run's algorithm."""
        return self.cfg.train.algo

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions (n, N, 2) in [-1, 1] for obs (n, N, D), D = the run's obs_dim."""
        return self.learner.act(obs, deterministic=True)

    def actor_fn(self):
        """`act`, or None for the random policy (as `swarmctl.evaluation` expects)."""
        return None if self.learner is None else self.act

    def policy_state(self) -> dict | None:
        """The actors' weights (for Ray workers), None for the random policy."""
        return None if self.learner is None else self.learner.policy_state()


def load_policy(run_dir: Path, which: str = "latest", *, averaged: bool = True) -> LoadedPolicy:
    """The policy of run `run_dir` from checkpoint `which` (`latest`, `best` or a snapshot
    `ep<N>`, the policy after N episodes, see `snapshots`); averaged:
    fly the Polyak-averaged actor where the run kept one (`sac.policy_avg_tau` > 0), else the
    live actor (a policy-only copy, a reference or a snapshot, holds one actor either way).

    SwarmctlError (one line) if the folder, run or checkpoint is missing or damaged."""
    from swarmctl.store.checkpoints import load_checkpoint
    from swarmctl.training import make_learner

    snap = re.fullmatch(r"ep(\d+)", which)
    if which not in CHECKPOINTS and snap is None:
        raise SwarmctlError(f"--checkpoint must be one of {', '.join(CHECKPOINTS)} or a snapshot ep<N>, got {which!r}")
    if not run_dir.is_dir():
        raise SwarmctlError(f"run folder {run_dir} does not exist")
    if snap is None:
        path = run_dir / "checkpoints" / f"{which}.pt"
    else:
        path = run_dir / "checkpoints" / "snapshots" / f"ep{int(snap.group(1)):05d}.pt"
        if not path.is_file():
            have = snapshots(run_dir)
            raise SwarmctlError(f"{run_dir} has no snapshot {which} (" + (f"it has {len(have)}, ep{have[0]}..ep{have[-1]})" if have
                                else "it has none: train with --set train.snapshot_every=N)"))
    if not path.is_file():
        raise SwarmctlError(f"{run_dir} has no checkpoint ({path.name} missing)")
    ck = load_checkpoint(path)
    try:
        cfg = config_from_dict(tomllib.loads(ck["meta"]["config_toml"]))
        learner = make_learner(cfg, int(ck["meta"]["n_uavs"]))
        if learner is not None and ck["meta"].get("policy_only"):  # a reference copy or a snapshot
            learner.load_policy_state({k: v.numpy() for k, v in ck["policy"].items()})
        elif learner is not None:
            learner.load_state_dict(ck["learner"])
            if averaged:
                learner.use_averaged_actor()  # a no-op without an average
    except (KeyError, RuntimeError, tomllib.TOMLDecodeError, ValueError) as err:
        raise SwarmctlError(f"checkpoint {path} does not match its config ({type(err).__name__})") from None
    return LoadedPolicy(cfg, learner, str(path), int(ck["counters"]["episodes"]))


def flown_with(policy: LoadedPolicy, overrides: list[str] | tuple[str, ...]) -> LoadedPolicy:
    """`policy` (same actors) flown under `env.key=value` overrides (as `--set`, e.g.
    `env.plan_saturate=true`, session 40). Only `env.*` keys, and none that changes the
    observation's width (the actors could not read it); SwarmctlError (one line, naming the
    override or key) otherwise, or for an unknown key or bad value."""
    from dataclasses import replace

    from swarmctl.configfile import apply_overrides, to_dict
    from swarmctl.env.observations import obs_dim

    for text in overrides:
        if not text.strip().startswith("env."):
            raise SwarmctlError(f"a policy can be flown with env.* settings only, got {text!r}")
    cfg = config_from_dict(apply_overrides(to_dict(policy.cfg), overrides))  # ConfigError names the key
    if obs_dim(cfg.env.observation) != obs_dim(policy.cfg.env.observation):
        raise SwarmctlError(f"{', '.join(overrides)} changes the observation's width: the actors cannot fly it")
    return replace(policy, cfg=cfg)


def snapshots(run_dir: Path) -> list[int]:
    """The episode counts of run `run_dir`'s policy snapshots (checkpoints/snapshots/ep<N>.pt,
    `train.snapshot_every`), ascending; [] if none."""
    folder = run_dir / "checkpoints" / "snapshots"
    found = (re.fullmatch(r"ep(\d+)\.pt", p.name) for p in folder.glob("ep*.pt")) if folder.is_dir() else ()
    return sorted(int(m.group(1)) for m in found if m)


def random_policy(cfg: Config | None = None) -> LoadedPolicy:
    """The uniform random policy (the paper's random baseline) on `cfg` (default config)."""
    from dataclasses import replace

    cfg = cfg or Config()
    return LoadedPolicy(replace(cfg, train=replace(cfg.train, algo="random")), None, "random", 0)
