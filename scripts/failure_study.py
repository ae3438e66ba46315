"""What ends the failed episodes of an evaluation, wingman by wingman (docs/learning.md, session 32).

    python scripts/failure_study.py RUN [RUN ...] [--wingmen 3] [--obstacles 10] [--perturb-goal]
                                    [--episodes 100] [--seed 2026] [--shield 0] [--trace T]

Flies each run's policy (deterministic, the averaged actor) on the same episodes as
`swarmctl eval --run RUN --wingmen K --obstacles M [--perturb-goal] --seed S --shield H`
(`swarmctl.sweep.cell_env`, `swarmctl.evaluation.chunk_plan`) and prints one JSON line per
run: the success rate and the failed episodes by kind, `leader_zone`, `leader_out`,
`timeout`, and for episodes the wingmen failed, how many have a wingman in a zone
(`wingman_zone`), off the plane (`wingman_out`), still flying when the episode ended
(`wingman_not_arrived`), arrived the arrival window or more before the leader
(`wingman_early`) or after it (`wingman_late`); an episode counts once per kind it has.
`per_wingman` gives the same five counts for each wingman slot (lists of K), `early_by_s`
the sorted leads of the early arrivals in s. `unescapable_starts` counts the episodes with a
UAV that no command could keep off a zone at the start (`escapable`), `failed_unescapable`
those of them that failed: a failure with an escapable start is the policy's.
`--trace T` adds `traces`: for every wingman lost in a zone, its state 0, 1, ..., T s before
the step it was lost (session 39): distance to the nearest zone rim and its slot's (m, < 0
inside), |P - Q| and |P - L| (m), speed (m/s), its action, and where the layout has them the
planner's cos / sin (planned - own heading) and, where it has it, the time-to-zone urgency
(columns 12-13 or 12-14).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import swarmctl.env.metrics as M
from swarmctl.env import SwarmEnv
from swarmctl.env.geometry import segment_distance
from swarmctl.env.observations import PLAN_LAYOUTS, TTC_LAYOUTS
from swarmctl.evaluation import chunk_plan
from swarmctl.policy import load_policy
from swarmctl.sweep import cell_env
from swarmctl.training import torch_threads

KINDS = ("wingman_zone", "wingman_out", "wingman_not_arrived", "wingman_early", "wingman_late")
EARLY = KINDS.index("wingman_early")
ESCAPE_TURNS_S = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 6.0)  # s of hard turn tried before flying straight
ESCAPE_HORIZON_S = 6.0  # s an escape must keep every rim off (a half turn takes 2.6-5.2 s)


def escapable(env: SwarmEnv) -> np.ndarray:
    """(n, N) bool: whether each UAV, from its state now, keeps off every zone for ESCAPE_HORIZON_S
    s by turning at its full rate one way or the other for one of ESCAPE_TURNS_S s, decelerating
    at its full rate throughout, then flying straight (explicit Euler at env.cfg.dt and the swept
    zone test of the env's step, zones where they are). False: no such command clears the
    zones; the plane's edges and the other UAVs are not considered."""
    dt, start = env.cfg.dt, (env.pos, env.heading, env.speed)
    zones, radius = env.obst_pos[:, None], env.obst_radius[:, None]  # (n, 1, M, 2), (n, 1, M)
    out = np.zeros(env.heading.shape, dtype=bool)
    for side in (1.0, -1.0):
        for turn_s in ESCAPE_TURNS_S:
            pos, heading, speed = (x.copy() for x in start)
            clear = np.ones(heading.shape, dtype=bool)
            for step in range(round(ESCAPE_HORIZON_S / dt)):
                new = pos + (speed * dt)[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
                heading = heading + side * env.turn_max * dt * (step < round(turn_s / dt))
                speed = np.maximum(speed - env.accel_max * dt, env.speed_min)
                clear &= (segment_distance(pos[:, :, None] - zones, new[:, :, None] - zones) >= radius).all(axis=-1)
                pos = new
            out |= clear
    return out


def _wingman_kinds(env: SwarmEnv) -> np.ndarray:
    """(n, K, 5) bool: what each wingman of a finished batch did, in KINDS order."""
    pos, cfg = env.pos[:, 1:], env.cfg
    outside = (pos[..., 0] < 0) | (pos[..., 0] > cfg.width) | (pos[..., 1] < 0) | (pos[..., 1] > cfg.height)
    lost = ~env.alive[:, 1:]
    arrived = env.arrived[:, 1:] & ~lost
    lead = env.arrive_step[:, :1] - env.arrive_step[:, 1:]  # (n, K) steps, > 0: the wingman first
    both = arrived & env.arrived[:, :1]
    return np.stack([lost & ~outside, lost & outside, ~lost & ~arrived,
                     both & (lead >= env.window_steps), both & (-lead >= env.window_steps)], axis=-1)


def _traces(env: SwarmEnv, hist: list[tuple], trace_s: int, first: int) -> list[dict]:
    """The `--trace` records of a finished batch: hist holds (pos (n, N, 2), speed (n, N),
    obs (n, N, D), action (n, N, 2), alive (n, N)) before each step; episodes numbered from first."""
    pos, speed, obs, action, alive = (np.stack(x) for x in zip(*hist))  # (T, n, N, ...)
    steps_per_s, out = round(1.0 / env.cfg.dt), []
    cols = 15 if env.cfg.observation in TTC_LAYOUTS else 14 if env.cfg.observation in PLAN_LAYOUTS else 0  # planner columns 12..
    for e, k in zip(*np.nonzero(_wingman_kinds(env)[..., 0])):  # lost in a zone
        k1, last = k + 1, int(np.flatnonzero(alive[:, e, k + 1]).max())
        for back in range(trace_s, -1, -1):
            t = max(last - back * steps_per_s, 0)
            p, slot = pos[t, e, k1], pos[t, e, 0] + env.slot_offset[k]
            rim = np.linalg.norm(env.obst_pos[e] - p, axis=-1) - env.obst_radius[e]
            slot_rim = np.linalg.norm(env.obst_pos[e] - slot, axis=-1) - env.obst_radius[e]
            rec = {"episode": first + int(e), "wingman": int(k1), "s_before": back, "rim_m": round(float(rim.min()), 1),
                   "slot_rim_m": round(float(slot_rim.min()), 1), "slot_m": round(float(np.linalg.norm(p - slot)), 1),
                   "leader_m": round(float(np.linalg.norm(p - pos[t, e, 0])), 1), "speed": round(float(speed[t, e, k1]), 1),
                   "action": [round(float(x), 3) for x in action[t, e, k1]]}
            if cols:
                rec["plan_cos_sin_ttc"] = [round(float(x), 3) for x in obs[t, e, k1, 12:cols]]
            out.append(rec)
    return out


def study(run: Path, *, wingmen: int, obstacles: int, perturb_goal: bool, episodes: int, seed: int, shield: float,
          trace: int = -1) -> dict:
    """The failure counts of one run's policy (see the module docstring); trace >= 0 adds `traces`."""
    pol = load_policy(run)
    cfg = cell_env(pol, wingmen, obstacles, dt=0.1, scenario=None, perturb_goal=perturb_goal, shield=shield)
    act = pol.actor_fn()
    outcomes, kinds, leads, stuck, traces = [], [], [], [], []
    for n, chunk_seed in chunk_plan(episodes, seed):
        env = SwarmEnv(cfg, pol.cfg.reward, n_envs=n, seed=chunk_seed, auto_reset=False)
        obs, outcome, hist = env.reset(), np.full(n, -1), []
        stuck.append(~escapable(env).all(axis=1))
        while not env.done.all():
            action = act(obs)
            if trace >= 0:
                hist.append((env.pos.copy(), env.speed.copy(), obs.copy(), action.copy(), env.alive.copy()))
            res = env.step(action)
            obs = res.next_obs
            if res.episodes is not None:
                outcome[res.episodes.env] = res.episodes.outcome
        if trace >= 0:
            traces += _traces(env, hist, trace, sum(len(o) for o in outcomes))
        w = _wingman_kinds(env) & (outcome == M.WINGMEN_LATE)[:, None, None]  # only episodes the wingmen failed
        outcomes.append(outcome)
        kinds.append(w)
        leads.append(((env.arrive_step[:, :1] - env.arrive_step[:, 1:]) * cfg.dt)[w[..., EARLY]])
    outcome, w, stuck = np.concatenate(outcomes), np.concatenate(kinds), np.concatenate(stuck)
    out = {"run": str(run), "wingmen": wingmen, "obstacles": obstacles, "perturb_goal": perturb_goal, "episodes": episodes,
           "seed": seed, "shield": shield, "success": float((outcome == M.SUCCESS).mean()),
           "leader_zone": int((outcome == M.LEADER_COLLISION).sum()), "leader_out": int((outcome == M.LEADER_OUT).sum()),
           "timeout": int((outcome == M.TIMEOUT).sum())}
    out.update({kind: int(w[..., i].any(axis=1).sum()) for i, kind in enumerate(KINDS)})
    out["per_wingman"] = {kind: w[..., i].sum(axis=0).tolist() for i, kind in enumerate(KINDS)}
    out["early_by_s"] = sorted(round(float(x), 1) for x in np.concatenate(leads))
    out["unescapable_starts"] = int(stuck.sum())
    out["failed_unescapable"] = int((stuck & (outcome != M.SUCCESS)).sum())
    if trace >= 0:
        out["traces"] = traces
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--wingmen", type=int, default=3)
    ap.add_argument("--obstacles", type=int, default=10)
    ap.add_argument("--perturb-goal", action="store_true")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--shield", type=float, default=0.0, help="geofence shield look-ahead in s (0: off)")
    ap.add_argument("--trace", type=int, default=-1, metavar="T", help="trace each wingman lost in a zone T s back (-1: off)")
    a = ap.parse_args()
    torch_threads()
    for run in a.runs:
        print(json.dumps(study(run, wingmen=a.wingmen, obstacles=a.obstacles, perturb_goal=a.perturb_goal,
                               episodes=a.episodes, seed=a.seed, shield=a.shield, trace=a.trace)), flush=True)


if __name__ == "__main__":
    main()
