"""Monte Carlo evaluation over a grid of swarm sizes and obstacle counts (`swarmctl eval`).

    cells = grid(parse_counts("1..5", "--wingmen", minimum=1), parse_counts("1..10", "--obstacles", minimum=0))
    results = evaluate_grid(policy, cells, episodes=100, seed=12345, dt=0.1)
    results[0].summary()    # {"wingmen": 1, "obstacles": 1, "episodes": 100, "msr": ..., ...}

Each cell is one batched evaluation (`swarmctl.evaluation.evaluate`) of the deterministic
policy, on the policy's own configuration with `env.wingmen`, `env.obstacles`, `env.dt` and
the scenario options replaced.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from swarmctl.env import EpisodeRecords
from swarmctl.errors import SwarmctlError
from swarmctl.evaluation import evaluate_traced, trace_first

# Failed episodes by outcome (summary keys), in the order of `swarmctl.env.OUTCOMES[1:]`.
FAIL_KEYS = ("fail_leader_collision", "fail_leader_out", "fail_timeout", "fail_wingmen")
MAX_COUNT = 64


def parse_counts(text: str, flag: str, *, minimum: int) -> list[int]:
    """`"1..10"` (inclusive range), `"1,3,5"` (a list) or `"4"` as sorted distinct ints >= `minimum`.

    SwarmctlError naming `flag` for anything else (`10..1`, `abc`, values below `minimum`)."""
    s = text.strip()
    m = re.fullmatch(r"(\d+)\s*\.\.\s*(\d+)", s)
    if m:
        lo, hi = int(m.group(1)), int(m.group(2))
        if lo > hi:
            raise SwarmctlError(f"{flag} {text!r}: the range must go up (lo..hi with lo <= hi)")
        values = list(range(lo, hi + 1))
    elif re.fullmatch(r"\d+(\s*,\s*\d+)*", s):
        values = sorted({int(v) for v in s.split(",")})
    else:
        raise SwarmctlError(f"{flag} {text!r}: expected a number, a list like 1,3,5 or a range like 1..10")
    if values[0] < minimum:
        raise SwarmctlError(f"{flag} {text!r}: values must be >= {minimum}")
    if values[-1] > MAX_COUNT:
        raise SwarmctlError(f"{flag} {text!r}: values must be <= {MAX_COUNT}")
    return values


def failure_counts(outcome: np.ndarray, wingmen_lost: np.ndarray) -> dict[str, int]:
    """The summary's failure keys from episode records: outcome (k,) codes into
    `swarmctl.env.OUTCOMES` counted per failure kind (FAIL_KEYS), and wingmen_lost (k,)
    summed."""
    fails = np.bincount(np.asarray(outcome, dtype=np.int64), minlength=len(FAIL_KEYS) + 1)[1:len(FAIL_KEYS) + 1]
    return {**{key: int(n) for key, n in zip(FAIL_KEYS, fails)}, "wingmen_lost": int(np.sum(wingmen_lost))}


def grid(wingmen: list[int], obstacles: list[int]) -> list[tuple[int, int]]:
    """Every (wingmen, obstacles) cell, wingmen-major."""
    return [(k, m) for k in wingmen for m in obstacles]


@dataclass(frozen=True)
class CellResult:
    """One (wingmen, obstacles) cell: its episode records and the env it ran on (dt in s)."""

    wingmen: int
    obstacles: int
    dt: float
    records: EpisodeRecords
    trace: dict | None = None  # trajectories of the first episodes (`trace_first`)

    def summary(self) -> dict:
        """Table 4's metrics: rates as fractions in [0, 1]; duration = mean J_T in steps;
        path_length (m), energy, abruptness (steps): means over episodes of the per-UAV means;
        collisions: UAVs that hit a zone, summed over the episodes (J_CN); fail_*: failed
        episodes by outcome (leader hit a zone, leader left the plane, timeout, a wingman late,
        early, missed or lost), which add up to episodes - successes; wingmen_lost: wingmen
        that hit a zone or left the plane, summed over the episodes."""
        r = self.records
        return {
            "wingmen": self.wingmen, "obstacles": self.obstacles, "episodes": len(r),
            "msr": float(r.success.mean()), "fkr": float(r.fkr.mean()),
            "fkr_leader_distance": float(r.fkr_leader_distance.mean()), "duration": float(r.steps.mean()),
            "path_length": float(r.path_length.mean()), "energy": float(r.energy.mean()),
            "collisions": int(r.collisions.sum()), "abruptness": float(r.abruptness.mean()),
            **failure_counts(r.outcome, r.wingmen_lost),
        }


def cell_env(policy, wingmen: int, obstacles: int, *, dt: float, scenario: str | None, perturb_goal: bool,
             shield: float | None = None):
    """The policy's EnvConfig for one cell; shield: the geofence shield's look-ahead in s
    (`env.shield_horizon`, 0 off; None keeps the run's), flown in every episode or in none."""
    env = policy.cfg.env
    return replace(env, wingmen=wingmen, obstacles=obstacles, obstacles_max=0, dt=dt, scenario=scenario or env.scenario,
                   goal_perturb=perturb_goal or env.goal_perturb,
                   shield_horizon=env.shield_horizon if shield is None else shield, shield_fraction=1.0)


def evaluate_grid(policy, cells: list[tuple[int, int]], *, episodes: int, seed: int, dt: float,
                  scenario: str | None = None, perturb_goal: bool = False, shield: float | None = None, pool=None,
                  keep: int = 3, on_cell: Callable[[CellResult], None] | None = None) -> list[CellResult]:
    """Evaluate `policy` (a `swarmctl.policy.LoadedPolicy`) on every cell, tracing the first
    `keep` episodes of each; `pool` (a WorkerPool) spreads each cell's episodes over Ray
    workers with the same result; shield as in `cell_env`."""
    if episodes < 1:
        raise SwarmctlError(f"--episodes must be >= 1, got {episodes}")
    out = []
    for k, m in cells:
        env_cfg = cell_env(policy, k, m, dt=dt, scenario=scenario, perturb_goal=perturb_goal, shield=shield)
        if pool is None:
            rec, trace = evaluate_traced(policy.actor_fn(), env_cfg, policy.cfg.reward, episodes=episodes, seed=seed, keep=keep)
        else:
            rec = pool.evaluate(policy.policy_state(), env_cfg, episodes=episodes, seed=seed)
            trace = trace_first(policy.actor_fn(), env_cfg, policy.cfg.reward, episodes=episodes, seed=seed, keep=keep) if keep else None
        res = CellResult(k, m, dt, rec, trace)
        out.append(res)
        if on_cell is not None:
            on_cell(res)
    return out


def records_columns(rec: EpisodeRecords) -> dict[str, np.ndarray]:
    """Episode records as named columns (bools as uint8), as run.h5 stores them."""
    return {name: (np.asarray(v).astype(np.uint8) if np.asarray(v).dtype == np.bool_ else np.asarray(v)) for name, v in rec._asdict().items()}
