"""Diagnostic: the run's learned leader with a hand-written wingman, against its learned wingman.

    python scripts/heuristic_wingman.py RUN_DIR [--dt 1.0] [--episodes 200] [--seed 777] [--switch 1500]

The hand-written wingman acts on its own observation only (the paper's 10 values: own
position, heading and speed, goal, nearest zone centre, leader position) and on its slot
offset Q_k - L, which is a constant of the formation (with one wingman: 300 m east of the
leader). It pursues its slot, with a speed proportional to the slot distance
(v* = 150 m/s + 0.5 /s * d, clipped to the wingman's range), and once the leader is within
`--switch` m of the goal it flies to the goal instead, keeping its own distance to the goal
close to the leader's (v* = 150 m/s + 0.5 /s * (d_own - d_leader)). Turns point it at the
target, bent away from the nearest zone within 700 m. No learning, no memory.

Both policies fly the same episodes (`swarmctl.evaluation.evaluate`, deterministic leader);
the output is one JSON line per wingman policy: MSR, outcome mix, FKR and the wingman's
weighted return and unweighted per-term returns under the run's reward. It answers two
questions about a run that falls short of the learning target: can a wingman that sees only
the paper's observation succeed with this leader (an upper bound the learner could reach),
and does the run's reward prefer that wingman to the learned one (if so, the shortfall is in
learning, not in the reward's optimum).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmctl.config import TERMS
from swarmctl.env import OUTCOMES
from swarmctl.env.core import SwarmEnv
from swarmctl.env.geometry import wrap_angle
from swarmctl.env.observations import BODY_FRAME, GOAL_SCALE, PLAN_PLUS, PLUS_LAYOUTS, REL_SCALE, body_frame
from swarmctl.evaluation import evaluate
from swarmctl.policy import load_policy
from swarmctl.training import torch_threads

CRUISE = 150.0  # m/s, speed command at zero error
GAIN = 0.5  # 1/s, speed command per m of error
AVOID = 700.0  # m, zone-centre distance below which turns bend away from the zone


def heuristic_wingmen(obs: np.ndarray, slot: np.ndarray, cfg, dt: float, switch: float) -> np.ndarray:
    """Actions (n, K, 2) in [-1, 1] for the wingmen's observations obs (n, K, D), in the
    "paper" or a body-frame layout (`cfg.observation`; the goal and zone are turned back into
    plane coordinates from the wingman's own position and heading; only the first 10
    columns are used).

    slot (K, 2) m: each wingman's slot offset from the leader; cfg: EnvConfig (plane size,
    wingman kinematics); dt s; switch m: leader-to-goal distance at which wingmen head for the goal.
    """
    w, h, wm = cfg.width, cfg.height, cfg.wingman
    x, y = (obs[..., 0] + 1) * w / 2, (obs[..., 1] + 1) * h / 2
    psi = obs[..., 2] * np.pi
    v = wm.speed_min + (obs[..., 3] + 1) * (wm.speed_max - wm.speed_min) / 2
    if cfg.observation in BODY_FRAME:  # (forward, left) back to the plane: the inverse rotation
        gx, gy = np.moveaxis(body_frame(obs[..., 4:6] * GOAL_SCALE, -psi), -1, 0) + np.stack([x, y])
        ox, oy = np.moveaxis(body_frame(obs[..., 6:8] * REL_SCALE, -psi), -1, 0) + np.stack([x, y])
    else:
        gx, gy = (obs[..., 4] + 1) * w / 2, (obs[..., 5] + 1) * h / 2
        ox, oy = (obs[..., 6] + 1) * w / 2, (obs[..., 7] + 1) * h / 2
    lx, ly = (obs[..., 8] + 1) * w / 2, (obs[..., 9] + 1) * h / 2
    d_own, d_lead = np.hypot(gx - x, gy - y), np.hypot(gx - lx, gy - ly)
    sx, sy = lx + slot[None, :, 0], ly + slot[None, :, 1]
    final = d_lead < switch
    tx, ty = np.where(final, gx, sx), np.where(final, gy, sy)
    v_cmd = CRUISE + GAIN * np.where(final, d_own - d_lead, np.hypot(sx - x, sy - y))
    v_cmd = np.clip(v_cmd, wm.speed_min, wm.speed_max)
    rx, ry = x - ox, y - oy
    d_zone = np.maximum(np.hypot(rx, ry), 1.0)
    push = 2.0 * np.clip((AVOID - d_zone) / 500.0, 0.0, 1.0)
    to_target = np.arctan2(ty - y, tx - x)
    bearing = np.arctan2(np.sin(to_target) + push * ry / d_zone, np.cos(to_target) + push * rx / d_zone)
    err = wrap_angle(bearing - psi)
    turn = np.clip(err / (wm.turn_rate_max * dt), -1.0, 1.0)
    accel = np.clip((v_cmd - v) / (wm.accel_max * dt), -1.0, 1.0)
    return np.stack([accel, turn], axis=-1).astype(np.float32)


def summary(name: str, rec) -> dict:
    """One JSON-able row of results for a wingman policy."""
    terms = rec.terms_wingmen.mean(axis=0)
    return {
        "wingman": name, "episodes": len(rec), "msr": float(rec.success.mean()),
        "outcomes": dict(zip(OUTCOMES, np.bincount(rec.outcome, minlength=len(OUTCOMES)).tolist())),
        "fkr": float(rec.fkr.mean()), "return_wingmen": float(rec.return_wingmen.mean()),
        "return_leader": float(rec.return_leader.mean()),
        "terms_wingmen": {n: round(float(v), 2) for n, v in zip(TERMS, terms)},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--dt", type=float, default=1.0)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--switch", type=float, default=1500.0, help="m; 0: pursue the slot until the leader arrives")
    args = ap.parse_args()
    torch_threads()
    pol = load_policy(args.run)
    if pol.learner is None or pol.cfg.env.observation in PLUS_LAYOUTS + (PLAN_PLUS,):
        raise SystemExit("needs a SAC/MADDPG run without masac-ca+'s slot-aware observation")
    env_cfg = replace(pol.cfg.env, dt=args.dt)
    slot = SwarmEnv(env_cfg, pol.cfg.reward, n_envs=1, seed=0).slot_offset  # (K, 2), a constant of the formation

    def mixed(obs: np.ndarray) -> np.ndarray:
        act = pol.act(obs).copy()
        act[:, 1:] = heuristic_wingmen(obs[:, 1:], slot, env_cfg, args.dt, args.switch)
        return act

    for name, act in (("learned", pol.act), ("heuristic", mixed)):
        rec = evaluate(act, env_cfg, pol.cfg.reward, episodes=args.episodes, seed=args.seed)
        print(json.dumps({"run": str(args.run), "dt": args.dt, "seed": args.seed, **summary(name, rec)}))


if __name__ == "__main__":
    main()
