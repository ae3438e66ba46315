"""Throughput and memory benchmark of the batched swarm env (`swarmctl.env.SwarmEnv`).

    python benchmarks/env.py            # readable table, then the JSON on the last line
    python benchmarks/env.py --json     # only the JSON object (one line)
    python benchmarks/env.py --quick    # smoke test: fewer repeats, shorter runs

For every combination of n_envs in (1, 64, 1024), wingmen in (1, 4) and obstacles in
(1, 10) it times

* the batched env: one `SwarmEnv(n_envs=n)` stepped with uniform random actions in [-1, 1],
  drawn before the timed loop (a ring buffer of pre-generated batches), auto-reset on, so
  episodes finish and reset during the run and that cost is included;
* the per-env loop baseline: a list of n separate `SwarmEnv(n_envs=1)` instances (auto-reset
  on, same actions) stepped one after another in a Python loop; one "sweep" steps every
  env once, and a timed run always completes whole sweeps.

Each timing is a time-boxed run (`--budget` s, at least one step / sweep) repeated
`--repeats` times, batched and loop runs interleaved so drift on a noisy machine hits both
alike; the reported rate is the MEDIAN over repeats. Garbage collection is paused inside
the timed runs (as `timeit` does). Rates:

* env_steps_per_s = batched steps x n_envs / s (for the loop: single-env steps / s);
* uav_steps_per_s = env_steps_per_s x n_uavs (n_uavs = wingmen + 1);
* speedup = batched uav_steps_per_s / loop uav_steps_per_s (same scenario, same run).

The memory section sums `nbytes` of the numpy arrays held as attributes of the env and of
`env.stats` after `reset` (the state), and measures the tracemalloc peak of the temporaries
allocated during one `step` (max over a few steps), at n_envs in (1, 64, 1024, 4096); it fits
bytes = a + b n and reports bytes per env.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import tracemalloc
from typing import Any

import numpy as np

from common import machine_info, rounded, summarize, timed, verdict  # benchmarks/common.py
from swarmctl.config import Config
from swarmctl.env import SwarmEnv

N_ENVS = (1, 64, 1024)
WINGMEN = (1, 4)
OBSTACLES = (1, 10)
MEMORY_N_ENVS = (1, 64, 1024, 4096)
UAV_STEPS_TARGET = 1_000_000  # UAV-steps/s at 1024 envs, 1 wingman, 1 obstacle
SPEEDUP_TARGET = 50.0  # batched over per-env loop, same setting
ACTION_BUFFER_BYTES = 8 * 2**20  # size of the ring buffer of pre-generated actions


# ----------------------------------------------------------------------------- helpers


def env_config(wingmen: int, obstacles: int):
    cfg = Config()
    return dataclasses.replace(cfg.env, wingmen=wingmen, obstacles=obstacles), cfg.reward


def action_buffer(rng: np.random.Generator, n_envs: int, n_uavs: int, min_len: int = 4) -> np.ndarray:
    """(K, n_envs, n_uavs, 2) uniform actions in [-1, 1], K sized to ~ACTION_BUFFER_BYTES."""
    per_step = n_envs * n_uavs * 2 * 8
    k = int(max(min_len, min(512, ACTION_BUFFER_BYTES // per_step)))
    return rng.uniform(-1.0, 1.0, size=(k, n_envs, n_uavs, 2))


class Batched:
    """One batched env and its action ring buffer; `run` steps it for about `budget` seconds."""

    def __init__(self, wingmen: int, obstacles: int, n_envs: int, seed: int):
        env_cfg, reward_cfg = env_config(wingmen, obstacles)
        self.env = SwarmEnv(env_cfg, reward_cfg, n_envs=n_envs, seed=seed, auto_reset=True)
        self.env.reset()
        self.actions = action_buffer(np.random.default_rng(seed + 1), n_envs, self.env.n_uavs)
        self.k = 0

    def run(self, budget: float) -> tuple[int, int, float]:
        env, actions, n_buf = self.env, self.actions, self.actions.shape[0]
        k, steps, episodes = self.k, 0, 0
        clock = time.perf_counter
        t0 = clock()
        while True:
            res = env.step(actions[k])
            if res.episodes is not None:
                episodes += len(res.episodes)
            k = k + 1 if k + 1 < n_buf else 0
            steps += 1
            elapsed = clock() - t0
            if elapsed >= budget:
                break
        self.k = k
        return steps, episodes, elapsed


class Loop:
    """n_envs separate single-env SwarmEnvs stepped one after another in a Python loop."""

    def __init__(self, wingmen: int, obstacles: int, n_envs: int, seed: int):
        env_cfg, reward_cfg = env_config(wingmen, obstacles)
        self.envs = [SwarmEnv(env_cfg, reward_cfg, n_envs=1, seed=seed + i, auto_reset=True) for i in range(n_envs)]
        for env in self.envs:
            env.reset()
        n_uavs = wingmen + 1
        buf = action_buffer(np.random.default_rng(seed + 1), n_envs, n_uavs, min_len=2)
        # Pre-split into per-env (1, n_uavs, 2) arrays so the timed loop only indexes lists.
        self.actions = [[np.ascontiguousarray(buf[j, i : i + 1]) for i in range(n_envs)] for j in range(buf.shape[0])]
        self.k = 0

    def run(self, budget: float) -> tuple[int, int, float]:
        envs, actions, n_buf = self.envs, self.actions, len(self.actions)
        k, sweeps, episodes = self.k, 0, 0
        clock = time.perf_counter
        t0 = clock()
        while True:
            for env, a in zip(envs, actions[k]):
                res = env.step(a)
                if res.episodes is not None:
                    episodes += len(res.episodes)
            k = k + 1 if k + 1 < n_buf else 0
            sweeps += 1
            elapsed = clock() - t0
            if elapsed >= budget:
                break
        self.k = k
        return sweeps, episodes, elapsed


# ----------------------------------------------------------------------------- throughput


def bench_combo(n_envs: int, wingmen: int, obstacles: int, *, repeats: int, budget: float, seed: int) -> dict[str, Any]:
    n_uavs = wingmen + 1
    batched = Batched(wingmen, obstacles, n_envs, seed)
    t_build = time.perf_counter()
    loop = Loop(wingmen, obstacles, n_envs, seed)
    loop_build_s = time.perf_counter() - t_build

    # Warm-up: a few batched steps, a couple of steps of (at most 64 of) the loop's envs.
    batched.run(min(0.05, budget / 4))
    warm = loop.envs[:64]
    for j in range(2):
        for env, a in zip(warm, loop.actions[j % len(loop.actions)]):
            env.step(a)

    b_env_rates, l_env_rates = [], []
    b_steps = b_eps = l_sweeps = l_eps = 0
    b_time = l_time = 0.0
    for _ in range(repeats):  # interleaved, so drift on a noisy machine hits both
        steps, eps, secs = timed(batched.run, budget)
        b_env_rates.append(steps * n_envs / secs)
        b_steps, b_eps, b_time = b_steps + steps, b_eps + eps, b_time + secs
        sweeps, eps, secs = timed(loop.run, budget)
        l_env_rates.append(sweeps * n_envs / secs)
        l_sweeps, l_eps, l_time = l_sweeps + sweeps, l_eps + eps, l_time + secs

    b = summarize(b_env_rates)
    lp = summarize(l_env_rates)
    b_env, l_env = b["median"], lp["median"]
    return {
        "n_envs": n_envs,
        "wingmen": wingmen,
        "obstacles": obstacles,
        "n_uavs": n_uavs,
        "batched": {
            "batched_steps_per_s": b_env / n_envs,
            "env_steps_per_s": b_env,
            "uav_steps_per_s": b_env * n_uavs,
            "env_steps_per_s_min": b["min"],
            "env_steps_per_s_max": b["max"],
            "iqr_rel": b["iqr_rel"],
            "batched_steps_timed": b_steps,
            "episodes_finished": b_eps,
            "timed_s": b_time,
        },
        "loop": {
            "env_steps_per_s": l_env,
            "uav_steps_per_s": l_env * n_uavs,
            "env_steps_per_s_min": lp["min"],
            "env_steps_per_s_max": lp["max"],
            "iqr_rel": lp["iqr_rel"],
            "sweeps_timed": l_sweeps,
            "episodes_finished": l_eps,
            "timed_s": l_time,
            "build_s": loop_build_s,
        },
        "speedup": (b_env * n_uavs) / (l_env * n_uavs),
    }


# ----------------------------------------------------------------------------- memory


def state_bytes(env: SwarmEnv) -> int:
    """Sum of nbytes of the numpy arrays that are attributes of env and env.stats."""
    total = 0
    for obj in (env, env.stats):
        for value in vars(obj).values():
            if isinstance(value, np.ndarray):
                total += value.nbytes
    return total


def step_peak_bytes(env: SwarmEnv, actions: np.ndarray, steps: int) -> int:
    """Max over `steps` steps of the tracemalloc peak above the pre-step level."""
    peak = 0
    tracemalloc.start()
    try:
        for j in range(steps):
            base, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            res = env.step(actions[j % actions.shape[0]])
            _, top = tracemalloc.get_traced_memory()
            del res
            peak = max(peak, top - base)
    finally:
        tracemalloc.stop()
    return peak


def linear_fit(xs: list[int], ys: list[int]) -> dict[str, float]:
    x, y = np.asarray(xs, float), np.asarray(ys, float)
    slope, intercept = np.polyfit(x, y, 1)
    pred = slope * x + intercept
    ss_res = float(((y - pred) ** 2).sum())
    ss_tot = float(((y - y.mean()) ** 2).sum())
    return {
        "bytes_per_env": float(slope),
        "fixed_bytes": float(intercept),
        "r2": 1.0 - ss_res / ss_tot if ss_tot else 1.0,
        "max_rel_residual": float(np.max(np.abs(y - pred) / y)),
    }


def bench_memory(wingmen: int, obstacles: int, *, seed: int, steps: int) -> dict[str, Any]:
    env_cfg, reward_cfg = env_config(wingmen, obstacles)
    rows = []
    for n in MEMORY_N_ENVS:
        env = SwarmEnv(env_cfg, reward_cfg, n_envs=n, seed=seed, auto_reset=True)
        env.reset()
        actions = action_buffer(np.random.default_rng(seed + 1), n, env.n_uavs, min_len=2)[:8]
        sb = state_bytes(env)
        pk = step_peak_bytes(env, actions, steps)
        rows.append({
            "n_envs": n,
            "state_bytes": sb,
            "state_bytes_per_env": sb / n,
            "step_peak_bytes": pk,
            "step_peak_bytes_per_env": pk / n,
        })
        del env, actions
    ns = [r["n_envs"] for r in rows]
    state_fit = linear_fit(ns, [r["state_bytes"] for r in rows])
    peak_fit = linear_fit(ns, [r["step_peak_bytes"] for r in rows])
    # Linear: per-env bytes at 1024 and 4096 envs agree within 5 % and the fit is tight.
    big = [r for r in rows if r["n_envs"] >= 1024]
    per_env_state = [r["state_bytes_per_env"] for r in big]
    linear = (max(per_env_state) / min(per_env_state) - 1.0 < 0.05) and state_fit["r2"] > 0.999
    return {
        "wingmen": wingmen,
        "obstacles": obstacles,
        "rows": rows,
        "state_fit": state_fit,
        "step_peak_fit": peak_fit,
        "linear": bool(linear),
    }


# ----------------------------------------------------------------------------- report


def print_table(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 120)
    m = report["machine"]
    console.print(
        f"[bold]SwarmEnv benchmark[/bold]  cpus={m['cpu_count']} (usable {m['cpus_usable']})  numpy {m['numpy']}  "
        f"python {m['python']}  repeats={report['repeats']} x {report['budget_s']} s (median)"
    )
    table = Table(title="steps per second (median of repeats)")
    for col in ("n_envs", "wingmen", "obstacles", "env-steps/s", "UAV-steps/s", "loop UAV-steps/s", "speedup", "episodes", "IQR"):
        table.add_column(col, justify="right")
    for r in report["results"]:
        b, lp = r["batched"], r["loop"]
        table.add_row(
            str(r["n_envs"]), str(r["wingmen"]), str(r["obstacles"]),
            f"{b['env_steps_per_s']:,.0f}", f"{b['uav_steps_per_s']:,.0f}", f"{lp['uav_steps_per_s']:,.0f}",
            f"{r['speedup']:.1f}x", str(b["episodes_finished"]), f"{100 * b['iqr_rel']:.1f}%",
        )
    console.print(table)

    for mem in report["memory"]["configs"]:
        mt = Table(title=f"memory, wingmen={mem['wingmen']} obstacles={mem['obstacles']} (linear: {mem['linear']})")
        for col in ("n_envs", "state bytes", "state B/env", "step peak bytes", "step peak B/env"):
            mt.add_column(col, justify="right")
        for row in mem["rows"]:
            mt.add_row(
                str(row["n_envs"]), f"{row['state_bytes']:,}", f"{row['state_bytes_per_env']:,.0f}",
                f"{row['step_peak_bytes']:,}", f"{row['step_peak_bytes_per_env']:,.0f}",
            )
        console.print(mt)
        sf, pf = mem["state_fit"], mem["step_peak_fit"]
        console.print(
            f"  fit state = {sf['fixed_bytes']:,.0f} + {sf['bytes_per_env']:,.1f} n  (r2 {sf['r2']:.6f});  "
            f"step peak = {pf['fixed_bytes']:,.0f} + {pf['bytes_per_env']:,.1f} n  (r2 {pf['r2']:.6f})"
        )

    console.print(
        f"UAV-steps/s at 1024 envs, 1 wingman, 1 obstacle: {report['uav_steps_per_s_1024']:,.0f} "
        f"(target >= {UAV_STEPS_TARGET:,}): {verdict(report['meets_uav_steps_target'])}"
    )
    console.print(
        f"speedup vs per-env loop at the same setting: {report['speedup_vs_loop_1024']:.1f}x "
        f"(target >= {SPEEDUP_TARGET:g}x): {verdict(report['meets_speedup_target'])}"
    )
    console.print(f"runtime {report['runtime_s']:.1f} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the JSON object")
    parser.add_argument("--quick", action="store_true", help="smoke test: 2 repeats of 0.05 s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per measurement (default 5; quick 2)")
    parser.add_argument("--budget", type=float, default=None, help="seconds per timed run (default 0.35; quick 0.05)")
    args = parser.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (2 if args.quick else 5)
    budget = args.budget if args.budget is not None else (0.05 if args.quick else 0.35)
    if repeats < 1 or budget <= 0:
        parser.error("--repeats must be >= 1 and --budget > 0")

    def progress(msg: str) -> None:
        if not args.json:
            print(msg, file=sys.stderr, flush=True)

    t_start = time.perf_counter()
    results = []
    for wingmen in WINGMEN:
        for obstacles in OBSTACLES:
            for n_envs in N_ENVS:
                progress(f"timing n_envs={n_envs} wingmen={wingmen} obstacles={obstacles} ...")
                results.append(bench_combo(n_envs, wingmen, obstacles, repeats=repeats, budget=budget, seed=args.seed))
    progress("measuring memory ...")
    memory_configs = [bench_memory(w, o, seed=args.seed, steps=2 if args.quick else 4) for w, o in ((1, 1), (4, 10))]

    ref = next(r for r in results if (r["n_envs"], r["wingmen"], r["obstacles"]) == (1024, 1, 1))
    uav_rate = ref["batched"]["uav_steps_per_s"]
    speedup = ref["speedup"]
    report = {
        "benchmark": "swarmctl.env.SwarmEnv",
        "uav_steps_per_s_1024": uav_rate,
        "speedup_vs_loop_1024": speedup,
        "meets_uav_steps_target": bool(uav_rate >= UAV_STEPS_TARGET),
        "meets_speedup_target": bool(speedup >= SPEEDUP_TARGET),
        "targets": {"uav_steps_per_s_1024": UAV_STEPS_TARGET, "speedup_vs_loop_1024": SPEEDUP_TARGET},
        "repeats": repeats,
        "budget_s": budget,
        "statistic": "median",
        "quick": bool(args.quick),
        "seed": args.seed,
        "actions": "uniform [-1, 1], pre-generated ring buffer",
        "auto_reset": True,
        "machine": machine_info(),
        "results": results,
        "memory": {
            "n_envs": list(MEMORY_N_ENVS),
            "state": "sum of nbytes of numpy arrays that are attributes of env and env.stats, after reset",
            "step_peak": "tracemalloc peak above the pre-step level during one step (max over steps)",
            "linear": all(m["linear"] for m in memory_configs),
            "configs": memory_configs,
        },
    }
    report["runtime_s"] = time.perf_counter() - t_start
    if not args.json:
        print_table(report)
    print(json.dumps(rounded(report), separators=(",", ":")), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
