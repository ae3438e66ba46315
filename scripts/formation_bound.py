"""Diagnostic: how much formation keeping (FKR) a wingman could reach at all behind a run's leader.

    python scripts/formation_bound.py RUN_DIR [--wingmen 1..5] [--episodes 100] [--seed 2026]
                                              [--target slot|leader] [--horizon 40] [--samples 512]
                                              [--start-speed LO,HI]

An upper-bound probe for issue #6's FKR targets. The run's learned leader flies the Table 4
episodes (deterministic, dt 0.1, as `swarmctl eval`) and its actions are recorded. The same
episodes are then flown again with the leader's recorded actions replayed and every wingman
steered by a planner that **knows the leader's whole future path** (no learned wingman can):
a receding-horizon cross-entropy search (`--samples` action sequences, piecewise constant over
`--segment` steps, `--horizon` steps ahead, 3 refinements, replanned every segment) over the
wingman's exact kinematics (Eq. 2: explicit Euler, speed and turn-rate limits), scoring the
steps inside the formation tolerance (`slot`: within sigma = 150 m of its ideal slot, the FKR
of docs/metrics.md; `leader`: within 500 m of the leader, `fkr_leader_distance`), a small pull
toward it, and a large cost for a zone, the plane's edge or the goal circle before the leader
arrives (an arrived wingman holds where it is). Each wingman plans for its own slot; FKR counts
a step only when all are in at once. The leader is the run's, so the numbers bound what a
wingman can do with *this* leader; a leader that waited for its wingmen could allow more.
`--start-speed LO,HI` redraws the wingmen's initial speeds (both flights; e.g. `100,200`, the
leader's range) to show how much of the shortfall their fast starts explain: a wingman slows
by at most 8 m/s^2, so one that starts at 450 m/s needs 30 s, longer than a whole flight, to
come down to a leader's 150 m/s.

Prints one JSON line per swarm size: the learned wingmen's MSR / FKR / FKR by leader distance
on the same episodes, the planner's, the planner's FKR over the part of each episode after
its wingmen first reached formation (how much is lost to the approach from the start), and
both FKRs by the fastest wingman's start speed (100 m/s bins).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from swarmctl.env.core import SwarmEnv
from swarmctl.evaluation import chunk_plan
from swarmctl.policy import load_policy
from swarmctl.sweep import parse_counts
from swarmctl.training import torch_threads

SIGMA = 150.0  # m, formation tolerance (Table 2: 15 px)
NEAR_LEADER = 500.0  # m, the original code's formation distance (50 px)
CRASH = 1.0e4  # score of a zone hit, leaving the plane or an early arrival


@dataclass(frozen=True, kw_only=True)
class Planner:
    """Search settings: horizon and segment in env steps, samples per CEM refinement, target
    "slot" (within SIGMA of the ideal slot) or "leader" (within NEAR_LEADER of the leader)."""

    horizon: int = 40
    segment: int = 5
    samples: int = 512
    target: str = "slot"

    def __post_init__(self):
        if self.horizon < self.segment or self.horizon % self.segment or self.samples < 2 or self.target not in ("slot", "leader"):
            raise ValueError(f"bad planner settings: {self}")


def start(env_cfg, reward_cfg, n: int, seed: int, start_speed: tuple[float, float] | None) -> tuple[SwarmEnv, np.ndarray]:
    """A SwarmEnv with `n` fresh episodes drawn with `seed` and their observations (n, N, D).
    start_speed (lo, hi) m/s: redraw the wingmen's initial speeds uniformly in [lo, hi] (the
    scenario draws them in the wingman's whole range, 100-500 m/s); None keeps them."""
    env = SwarmEnv(env_cfg, reward_cfg, n_envs=n, seed=seed, auto_reset=False)
    obs = env.reset()
    if start_speed is not None:
        env.speed[:, 1:] = np.random.default_rng([seed, 7]).uniform(*start_speed, size=env.speed[:, 1:].shape)
        obs = env.obs = env._observe()
    return env, obs


def in_env_order(parts: list):
    """The EpisodeRecords of a batch (parts in the order episodes ended), sorted by sub-environment."""
    rec = type(parts[0]).concat(parts)
    order = np.argsort(rec.env, kind="stable")
    return type(rec)(*(np.asarray(f)[order] for f in rec))


def record_leader(pol, env_cfg, reward_cfg, n: int, seed: int, start_speed=None) -> tuple[np.ndarray, np.ndarray, object]:
    """Fly `n` episodes with the learned policy; returns the leader's actions (T, n, 2), its
    positions after each step (T + 1, n, 2) m (row 0 the start; rows past its episode repeat
    the last), and the EpisodeRecords of the learned swarm."""
    env, obs = start(env_cfg, reward_cfg, n, seed, start_speed)
    acts, pos, parts = [], [env.pos[:, 0].copy()], []
    while not env.done.all():
        a = pol.act(obs)
        acts.append(a[:, 0].copy())
        res = env.step(a)
        obs = res.next_obs
        pos.append(env.pos[:, 0].copy())
        if res.episodes is not None:
            parts.append(res.episodes)
    return np.array(acts), np.array(pos), in_env_order(parts)


def plan(env: SwarmEnv, lead_future: np.ndarray, lead_arrived_at: np.ndarray, t0: np.ndarray, mean: np.ndarray,
         planner: Planner, rng: np.random.Generator) -> np.ndarray:
    """Cross-entropy search for every wingman of every sub-environment at once.

    env: the SwarmEnv in its current state (wingmen positions, speeds, headings, zones, goal);
    lead_future (n, H, 2) m: the leader's positions after each of the next H = planner.horizon
    steps; lead_arrived_at (n,) the step at which the leader stops (arrives); t0 (n,) the
    current step; mean (n, K, S, 2) warm-start action means per segment (S = H / segment).
    Returns the best sequence found, (n, K, S, 2) actions in [-1, 1] per segment.
    """
    cfg, dt = env.cfg, env.cfg.dt
    wm = cfg.wingman
    seg, H = planner.segment, planner.horizon
    n_seg = H // seg  # Planner checks that seg divides H
    n, K = env.n_envs, env.n_uavs - 1
    std = np.full_like(mean, 0.6)
    offset = env.slot_offset  # (K, 2)
    target = lead_future[:, None, :H] + (offset[None, :, None] if planner.target == "slot" else 0.0)  # (n, K, H, 2)
    radius = SIGMA if planner.target == "slot" else NEAR_LEADER
    steps = t0[:, None] + 1 + np.arange(H)[None]  # (n, H)
    early = steps < lead_arrived_at[:, None]  # the goal circle would make the wingman hold early
    for _ in range(3):
        u = np.clip(mean[:, :, None] + std[:, :, None] * rng.standard_normal((n, K, planner.samples, n_seg, 2)), -1, 1)
        u[:, :, 0] = mean  # keep the current mean among the candidates
        u = np.repeat(u, seg, axis=3)  # (n, K, P, H, 2)
        p = np.broadcast_to(env.pos[:, 1:, None], (n, K, planner.samples, 2)).copy()
        psi = np.broadcast_to(env.heading[:, 1:, None], (n, K, planner.samples)).copy()
        v = np.broadcast_to(env.speed[:, 1:, None], (n, K, planner.samples)).copy()
        held = np.broadcast_to(env.arrived[:, 1:, None], (n, K, planner.samples)).copy()
        dead = np.zeros((n, K, planner.samples), dtype=bool)
        score = np.zeros((n, K, planner.samples))
        for h in range(H):
            fly = ~held & ~dead
            p = np.where(fly[..., None], p + (v * dt)[..., None] * np.stack([np.cos(psi), np.sin(psi)], -1), p)
            v = np.where(fly, np.clip(v + u[..., h, 0] * wm.accel_max * dt, wm.speed_min, wm.speed_max), v)
            psi = np.where(fly, psi + u[..., h, 1] * wm.turn_rate_max * dt, psi)
            zone = (np.linalg.norm(p[:, :, :, None] - env.obst_pos[:, None, None], axis=-1) < env.obst_radius[:, None, None]).any(-1)
            out = (p[..., 0] < 0) | (p[..., 0] > cfg.width) | (p[..., 1] < 0) | (p[..., 1] > cfg.height)
            in_goal = np.linalg.norm(p - env.goal[:, None, None], axis=-1) <= cfg.goal_radius
            bad = fly & (zone | out | (in_goal & early[:, None, None, h]))
            score -= CRASH * bad
            dead |= bad
            held |= fly & in_goal
            d = np.linalg.norm(p - target[:, :, None, h], axis=-1)
            score += np.where(dead, 0.0, (d < radius) - 0.01 * d / radius)
        # what the horizon cannot see: steps still needed to close the remaining gap at 500 m/s
        score -= np.where(dead | held, 0.0, np.maximum(d - radius, 0.0) / (wm.speed_max * dt))
        elite = np.argsort(-score, axis=-1)[..., : max(planner.samples // 8, 2)]
        best = np.take_along_axis(u[..., ::seg, :], elite[..., None, None], axis=2)  # (n, K, E, S, 2)
        mean, std = best.mean(axis=2), best.std(axis=2) + 0.05
    return np.take_along_axis(u[..., ::seg, :], elite[..., :1, None, None], axis=2)[:, :, 0]


def fly_planned(pol, env_cfg, reward_cfg, n: int, seed: int, planner: Planner, start_speed=None) -> tuple:
    """`n` episodes drawn with `seed`, flown by the learned swarm and again with the recorded
    leader and planning wingmen; returns the learned swarm's EpisodeRecords, the planned ones,
    each planned episode's FKR counted from the step its wingmen were first all in formation
    (n,), and the fastest wingman's start speed (n,) m/s."""
    lead_act, lead_pos, learned = record_leader(pol, env_cfg, reward_cfg, n, seed, start_speed)
    T = lead_act.shape[0]
    env, _ = start(env_cfg, reward_cfg, n, seed, start_speed)
    v0 = env.speed[:, 1:].max(axis=1)
    rng = np.random.default_rng(seed)
    K, S = env.n_uavs - 1, planner.horizon // planner.segment
    mean = np.zeros((n, K, S, 2))
    # the leader's positions, held at the last one for as long as the planned episode may outlast it
    pad = np.concatenate([lead_pos, np.repeat(lead_pos[-1:], planner.horizon + 2 * int(env.window_steps) + 2, axis=0)])
    moved = np.linalg.norm(np.diff(pad, axis=0), axis=-1) > 0  # (T + H, n): the leader still flies
    arrive = np.where(moved.any(0), moved.shape[0] - np.argmax(moved[::-1], axis=0), 0).astype(float)  # step it stopped
    first_in = np.full(n, -1)
    in_count = np.zeros(n)
    parts, t, cur = [], 0, np.zeros((n, K, 2))
    while not env.done.all():
        if t % planner.segment == 0:
            fut = np.moveaxis(pad[t + 1 : t + 1 + planner.horizon], 0, 1)  # (n, H, 2)
            mean = plan(env, fut, arrive, np.full(n, t), mean, planner, rng)
            cur = mean
            mean = np.concatenate([mean[:, :, 1:], mean[:, :, -1:]], axis=2)  # warm start: shift one segment
        a = np.zeros((n, env.n_uavs, 2))
        a[:, 0] = lead_act[t] if t < T else 0.0
        a[:, 1:] = cur[:, :, 0]
        live = ~env.done
        res = env.step(a)
        slot_d = np.linalg.norm(env.pos[:, 1:] - (env.pos[:, :1] + env.slot_offset), axis=-1)
        inside = (env.alive[:, 1:] & (slot_d < SIGMA)).all(axis=1) & live
        first_in = np.where((first_in < 0) & inside, t + 1, first_in)
        in_count += inside & (first_in >= 0)
        if res.episodes is not None:
            parts.append(res.episodes)
        t += 1
    rec = in_env_order(parts)
    after = np.where(first_in >= 0, in_count / np.maximum(rec.steps - first_in + 1, 1), 0.0)
    return learned, rec, after, v0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--wingmen", default="1..5")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--target", choices=("slot", "leader"), default="slot")
    ap.add_argument("--horizon", type=int, default=40, help="planning horizon, steps (dt 0.1)")
    ap.add_argument("--segment", type=int, default=5, help="steps per constant action piece (and per replan)")
    ap.add_argument("--samples", type=int, default=512, help="action sequences per refinement")
    ap.add_argument("--start-speed", default=None, metavar="LO,HI",
                    help="m/s: wingmen start at speeds drawn in [LO, HI] instead of their whole range (both swarms)")
    args = ap.parse_args()
    try:
        start_speed = tuple(float(x) for x in args.start_speed.split(",")) if args.start_speed else None
        if start_speed is not None and (len(start_speed) != 2 or not 0 < start_speed[0] <= start_speed[1]):
            raise ValueError(f"--start-speed must be LO,HI with 0 < LO <= HI, got {args.start_speed!r}")
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        planner = Planner(horizon=args.horizon, segment=args.segment, samples=args.samples, target=args.target)
    except ValueError as e:
        ap.error(str(e))
    torch_threads()
    pol = load_policy(args.run)
    for k in parse_counts(args.wingmen, "--wingmen", minimum=1):
        env_cfg = replace(pol.cfg.env, dt=pol.cfg.env.eval_dt, wingmen=k)
        t0 = time.perf_counter()
        parts = [fly_planned(pol, env_cfg, pol.cfg.reward, n, s, planner, start_speed) for n, s in chunk_plan(args.episodes, args.seed)]
        learned = type(parts[0][0]).concat([p[0] for p in parts])
        planned = type(parts[0][1]).concat([p[1] for p in parts])
        after = np.concatenate([p[2] for p in parts])
        v0 = np.concatenate([p[3] for p in parts])
        bins = {}
        for lo in range(100, 500, 100):
            m = (v0 >= lo) & (v0 < lo + 100 + (lo == 400))
            if m.any():
                bins[f"{lo}-{lo + 100}"] = {"episodes": int(m.sum()), "fkr_learned": float(learned.fkr[m].mean()),
                                            "fkr_planner": float(planned.fkr[m].mean())}
        print(json.dumps({
            "run": str(args.run), "wingmen": k, "episodes": args.episodes, "seed": args.seed, "target": args.target,
            "horizon": args.horizon, "samples": args.samples, "start_speed": start_speed,
            "learned": {"msr": float(learned.success.mean()), "fkr": float(learned.fkr.mean()),
                        "fkr_leader_distance": float(learned.fkr_leader_distance.mean())},
            "planner": {"msr": float(planned.success.mean()), "fkr": float(planned.fkr.mean()),
                        "fkr_leader_distance": float(planned.fkr_leader_distance.mean()),
                        "fkr_after_joining": float(after.mean()), "collisions": int(planned.collisions.sum())},
            "by_start_speed": bins,  # by the fastest wingman's start speed, m/s
            "seconds": round(time.perf_counter() - t0, 1),
        }), flush=True)


if __name__ == "__main__":
    main()
