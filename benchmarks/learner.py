"""Update-rate benchmark of the stacked SAC learner (`swarmctl.learner.sac.SacLearner`).

    python benchmarks/learner.py            # readable table, then the JSON on the last line
    python benchmarks/learner.py --json     # only the JSON object (one line)
    python benchmarks/learner.py --quick    # smoke test: fewer repeats, shorter runs

For a swarm of 1 leader + 1 wingman (n_uavs=2) and 1 leader + 4 wingmen (n_uavs=5) it times

* the real learner: `SacLearner(n_uavs=N, cfg=SacConfig(), seed)`; one "joint update" is one
  call of `update`, which updates every role (leader and the shared wingman networks) at once.
  The default `sac.backward = "fused"` computes the gradients with hand-written backward
  passes (`swarmctl/learner/fused.py`); the autograd reference (`sac.backward = "autograd"`,
  the same update) is timed beside it.
  The timed loop is what training pays per update:
  `learner.update(sample_batch(replay, cfg, rng))`: 3-step samples (the default
  `sac.n_step = 3`; `replay.sample` when it is 1), on a `Replay(capacity=20000)` filled with a
  few thousand random transitions first, chained as consecutive steps. The update-only rate (batches built
  before the timed loop, a ring of them reused) is reported beside it.
* a naive per-agent PyTorch baseline (`benchmarks/naive_sac.py`), the way most MASAC
  implementations are written: every
  agent (the leader and EACH wingman, so 2 agents at 1+1 and 5 at 1+4) has its own
  `nn.Linear` networks (actor D-256-256-4 with a tanh-squashed Gaussian head, twin Q
  (D N+2)-256-256-1, V D N-256-256-1 and a target V) and its own `torch.optim.Adam` per
  network (and for its log alpha), and the agents are updated one after another in a Python
  loop with the same losses as `SacLearner.update` (Eq. 17-20: Q vs r + gamma V_target(s'),
  V vs min_i Q_i(s, a~pi) - alpha log pi, actor alpha log pi - Q0(s, a~pi) with the critics
  frozen, alpha loss, soft update of the target V). One naive "joint update" updates every
  agent once; its timed loop also samples the replay once (one-step, as those implementations
  do; the n-step chains cost the real learner about 0.2 ms more) and builds every agent's tensors.

Observations are the default config's (`env.observation`, D = 12 values per UAV; the paper's
10 give a few % more updates/s). The matrix-product floor (`benchmarks/matmul_floor.py`): one
real update is profiled, and its matrix products alone (same shapes, contiguous random
operands, same threads) are timed, interleaved with the rest; no update can beat them.

Each timing is a time-boxed run (`--budget` s, at least one update) repeated `--repeats`
times after a warm-up, the variants of a swarm size interleaved so drift on a noisy
machine hits all alike; the reported rate is the MEDIAN over repeats. Garbage collection is
paused inside the timed runs (as `timeit` does). torch uses `--threads` intra-op threads
(default: the usable cores, `len(os.sched_getaffinity(0))`).

* joint_updates_per_s = SacLearner updates (sampling + role_batch included) / s at 1+1;
* naive_updates_per_s = naive joint updates (sampling included) / s at 1+1;
* speedup_vs_naive = joint_updates_per_s / naive_updates_per_s; `_4_wingmen` keys: 1+4;
* joint_updates_per_s_autograd (`_4_wingmen`: at 1+4), speedup_vs_autograd: the real learner
  with `sac.backward = "autograd"`, and joint_updates_per_s over it; backward: the default's;
* joint_updates_per_s_compiled (`_4_wingmen`: at 1+4), update_only_per_s_compiled,
  speedup_vs_naive_compiled: `sac.backward = "compiled"`, the fused update through
  `torch.compile` (the same equations; inductor's C++ kernels fuse the element-wise work);
  the `_compiled_bf16` keys: the same with `sac.bf16 = true` (the hidden-by-hidden products in
  bfloat16); compile_s: seconds of each one's first call, which compiles (about 30 s cold, a
  few seconds from inductor's on-disk cache); meets_*_target_compiled(_bf16): the targets for
  them. `--quick` times the float32 compiled variant at 1+1 only (no `_compiled_bf16` keys and
  no compiled `_4_wingmen` keys: each cold compile costs about 30-45 s of a smoke test);
  `--no-compile` times none of them (no `_compiled` keys, compile_s empty; the test suite's
  contract check, whose one compile tests/test_fused_update.py already pays);
* joint_updates_per_s_bf16: `sac.bf16 = true` with autograd (bfloat16 products, every layer);
* joint_updates_per_s_plain_critics, speedup_vs_naive_plain_critics: the real learner with
  `sac.critic_norm = false` (the paper's critics, like the naive loop's; the default
  layer-normalises them, session 8), at 1+1;
* update_only_per_s, naive_update_only_per_s: the same without sampling; per swarm size the
  results also give sampling_ms_per_update (the n-step sample + role_batch timed alone);
* gflop_per_update: the matrix products of one joint update at 1+1 (about 0.6 GFLOP);
  matmul_floor_updates_per_s: those products alone per second (the ceiling of
  joint_updates_per_s on this CPU), matmul_gflop_per_s the rate they reach, and
  matmul_share = joint update-only time spent in products at the floor's speed.

torch's OpenMP threads spin while waiting for each other, so on a machine whose cores are
busy with other jobs more threads can be many times SLOWER; `machine.load_avg_1min` (taken
before timing) shows the other load, and `--threads 1` is the fair setting there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from typing import Any

import numpy as np
import torch

from common import machine_info as base_machine_info, rounded, summarize, time_boxed, timed, usable_cpus, verdict  # benchmarks/common.py
from matmul_floor import gflop, products_step, update_products  # benchmarks/matmul_floor.py
from naive_sac import Naive  # benchmarks/naive_sac.py
from swarmctl.config import EnvConfig, SacConfig
from swarmctl.env.observations import obs_dim
from swarmctl.learner.batch import sample_batch
from swarmctl.learner.nets import native_bf16
from swarmctl.learner.replay import Replay
from swarmctl.learner.sac import ACT_DIM, SacLearner

WINGMEN = (1, 4)
BATCH_SIZE = 128
REPLAY_CAPACITY = 20_000
REPLAY_FILL = 4096  # random transitions added before timing
PREBUILT_BATCHES = 32  # ring of ready batches for the update-only runs
UPDATES_TARGET = 250.0  # joint updates/s at 1 leader + 1 wingman
SPEEDUP_TARGET = 3.0  # over the naive per-agent baseline, same setting
OBS = obs_dim(EnvConfig().observation)  # values per UAV observation in the default config


# ----------------------------------------------------------------------------- helpers


def fill_replay(n_uavs: int, rng: np.random.Generator, n: int = REPLAY_FILL) -> Replay:
    """A Replay holding n random transitions (some terminated, truncated or invalid rows)."""
    replay = Replay(capacity=REPLAY_CAPACITY, n_uavs=n_uavs, obs_dim=OBS)
    obs = rng.uniform(-1.0, 1.0, (n, n_uavs, OBS)).astype(np.float32)
    next_obs = np.clip(obs + rng.normal(0.0, 0.05, obs.shape), -1.0, 1.0).astype(np.float32)
    action = rng.uniform(-1.0, 1.0, (n, n_uavs, ACT_DIM)).astype(np.float32)
    reward = rng.normal(0.0, 1.0, (n, n_uavs)).astype(np.float32)
    terminated = rng.random((n, n_uavs)) < 0.01
    truncated = rng.random(n) < 0.005
    valid = rng.random((n, n_uavs)) < 0.95
    valid[:, 0] = True
    end = terminated.any(axis=1) | truncated
    next_obs[~end] = np.roll(obs, -1, axis=0)[~end]  # rows chain as steps of one stream (n-step targets)
    replay.add(obs, action, reward, next_obs, terminated, truncated, valid)
    return replay


def n_params(modules) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


# ----------------------------------------------------------------------------- real learner


class Joint:
    """The real learner; `full` samples + builds the role batch + updates, `update_only` updates."""

    def __init__(self, n_uavs: int, seed: int, **overrides: Any):
        cfg = dataclasses.replace(SacConfig(), **overrides)  # SacConfig fields, e.g. backward="autograd"
        self.learner = SacLearner(n_uavs=n_uavs, cfg=cfg, seed=seed, obs_dim=OBS)
        self.replay = fill_replay(n_uavs, np.random.default_rng(seed + 1))
        self.rng = np.random.default_rng(seed + 2)
        self.ring = [self._batch() for _ in range(PREBUILT_BATCHES)]
        self.k = 0

    def _batch(self):
        """A role batch as the trainer builds it (`sample_batch`: n-step samples by default)."""
        return sample_batch(self.replay, self.learner.cfg, self.rng)

    def full(self) -> None:
        self.learner.update(self._batch())

    def update_only(self) -> None:
        self.learner.update(self.ring[self.k])
        self.k = (self.k + 1) % len(self.ring)

    def sample_only(self) -> None:
        self._batch()

    def parameters(self) -> int:
        lr = self.learner
        return n_params((lr.actor, lr.qf, lr.vf)) + lr.log_alpha.numel()


# ----------------------------------------------------------------------------- measurement


# sac.backward = "compiled": the fused update through torch.compile; with sac.bf16 its hidden products in bf16
COMPILED = {"joint_compiled": {}, "joint_compiled_bf16": {"bf16": True}}  # variant -> Joint options


def bench_swarm(wingmen: int, *, repeats: int, budget: float, warmup: float, seed: int,
                compiled: tuple[str, ...] = tuple(COMPILED)) -> dict[str, Any]:
    """Every variant at 1 + `wingmen`; `compiled` names the torch.compile ones to time (() for none)."""
    n_uavs = wingmen + 1
    joint, joint_bf16 = Joint(n_uavs, seed), Joint(n_uavs, seed, bf16=True, backward="autograd")
    joint_autograd = Joint(n_uavs, seed, backward="autograd")
    naive = Naive(replay=joint.replay, seed=seed, batch_size=BATCH_SIZE, prebuilt=PREBUILT_BATCHES)  # same transitions, read only
    joint_plain = Joint(n_uavs, seed, critic_norm=False)
    products = update_products(joint.update_only)
    variants = {
        "joint": joint.full,
        "joint_autograd": joint_autograd.full,  # sac.backward = "autograd": the reference update
        "joint_bf16": joint_bf16.full,  # sac.bf16 = true: bfloat16 matmuls (autograd)
        "joint_plain_critics": joint_plain.full,  # sac.critic_norm = false: the paper's critics, as the naive loop
        "joint_update_only": joint.update_only,
        "naive": naive.full,
        "naive_update_only": naive.update_only,
        "matmul_floor": products_step(products, seed),  # the update's matrix products alone
    }
    compile_s = {}
    for name in compiled:
        j = Joint(n_uavs, seed, backward="compiled", **COMPILED[name])
        t0 = time.perf_counter()
        j.update_only()  # the first call compiles (inductor's on-disk cache makes later processes faster)
        compile_s[name] = time.perf_counter() - t0
        variants[name], variants[name + "_update_only"] = j.full, j.update_only
    for step in variants.values():  # warm-up: allocator, optimiser state, thread pool
        time_boxed(step)(warmup)

    rates: dict[str, list[float]] = {name: [] for name in variants}
    counts = {name: 0 for name in variants}
    secs = {name: 0.0 for name in variants}
    for _ in range(repeats):  # interleaved, so drift on a noisy machine hits all variants
        for name, step in variants.items():
            n, s = timed(time_boxed(step), budget)
            rates[name].append(n / s)
            counts[name] += n
            secs[name] += s

    out: dict[str, Any] = {"wingmen": wingmen, "n_uavs": n_uavs, "naive_agents": len(naive.agents)}
    for name in variants:
        st = summarize(rates[name])
        out[name] = {
            "updates_per_s": st["median"],
            "updates_per_s_min": st["min"],
            "updates_per_s_max": st["max"],
            "ms_per_update": 1e3 / st["median"],
            "iqr_rel": st["iqr_rel"],
            "updates_timed": counts[name],
            "timed_s": secs[name],
        }
    n, s = timed(time_boxed(joint.sample_only), budget / 4)
    out["compile_s"] = compile_s
    out["sampling_ms_per_update"] = 1e3 * s / n  # n-step sample + role_batch, timed alone
    out["joint"]["parameters"] = joint.parameters()
    out["naive"]["parameters"] = naive.parameters()
    j, ju = out["joint"]["updates_per_s"], out["joint_update_only"]["updates_per_s"]
    nv, nu = out["naive"]["updates_per_s"], out["naive_update_only"]["updates_per_s"]
    out["speedup_vs_naive"] = j / nv
    out["speedup_vs_naive_update_only"] = ju / nu
    floor = out["matmul_floor"]["updates_per_s"]
    out["gflop_per_update"] = gflop(products)
    out["matmul_products"] = len(products)
    out["matmul_gflop_per_s"] = out["gflop_per_update"] * floor
    out["matmul_share"] = ju / floor  # share of an update's time its products take at the floor's speed
    return out


# ----------------------------------------------------------------------------- report


def compiled_keys(r1: dict[str, Any], r4: dict[str, Any]) -> dict[str, float]:
    """The report's keys for the torch.compile variants timed at 1+1 (`r1`) and 1+4 (`r4`)."""
    out: dict[str, float] = {}
    for v in ("compiled", "compiled_bf16"):
        if f"joint_{v}" in r1:
            rate = r1[f"joint_{v}"]["updates_per_s"]
            out |= {f"joint_updates_per_s_{v}": rate, f"update_only_per_s_{v}": r1[f"joint_{v}_update_only"]["updates_per_s"],
                    f"speedup_vs_naive_{v}": rate / r1["naive"]["updates_per_s"]}
        if f"joint_{v}" in r4:
            rate = r4[f"joint_{v}"]["updates_per_s"]
            out |= {f"joint_updates_per_s_{v}_4_wingmen": rate, f"speedup_vs_naive_{v}_4_wingmen": rate / r4["naive"]["updates_per_s"]}
    return out


def machine_info() -> dict[str, Any]:
    return {**base_machine_info(), "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "mkldnn": bool(torch.backends.mkldnn.is_available()), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "native_bf16": native_bf16()}


def print_table(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 120)
    m = report["machine"]
    console.print(
        f"[bold]SacLearner update benchmark[/bold]  cpus={m['cpu_count']} (usable {m['cpus_usable']})  "
        f"torch {m['torch']} threads={report['torch_threads']}  batch={report['batch_size']}  "
        f"repeats={report['repeats']} x {report['budget_s']} s (median)"
    )
    table = Table(title="joint updates per second (median of repeats)")
    for col in ("swarm", "agents", "joint/s", "joint update-only/s", "sampling ms", "naive/s",
                "naive update-only/s", "speedup", "speedup update-only", "IQR joint"):
        table.add_column(col, justify="right")
    for r in report["results"]:
        table.add_row(
            f"1+{r['wingmen']}", str(r["naive_agents"]),
            f"{r['joint']['updates_per_s']:,.1f}", f"{r['joint_update_only']['updates_per_s']:,.1f}",
            f"{r['sampling_ms_per_update']:.2f}",
            f"{r['naive']['updates_per_s']:,.1f}", f"{r['naive_update_only']['updates_per_s']:,.1f}",
            f"{r['speedup_vs_naive']:.2f}x", f"{r['speedup_vs_naive_update_only']:.2f}x",
            f"{100 * r['joint']['iqr_rel']:.1f}%",
        )
    console.print(table)
    for r in report["results"]:
        console.print(
            f"1+{r['wingmen']}: {r['matmul_products']} matrix products, {r['gflop_per_update']:.2f} GFLOP per joint update; "
            f"alone they run {r['matmul_floor']['updates_per_s']:,.1f} times/s ({r['matmul_gflop_per_s']:.0f} GFLOP/s), "
            f"{100 * r['matmul_share']:.0f} % of an update's time"
        )
    console.print(
        f"1+1: sac.backward = {report['backward']!r} {report['joint_updates_per_s']:,.1f}/s, 'autograd' "
        f"{report['joint_updates_per_s_autograd']:,.1f}/s ({report['speedup_vs_autograd']:.2f}x); bf16 (autograd) "
        f"{report['joint_updates_per_s_bf16']:,.1f}/s; plain critics {report['joint_updates_per_s_plain_critics']:,.1f}/s"
    )
    console.print(
        f"joint updates/s at 1 leader + 1 wingman: {report['joint_updates_per_s']:,.1f} "
        f"(target >= {UPDATES_TARGET:g}): {verdict(report['meets_updates_target'])}"
    )
    console.print(
        f"speedup vs naive per-agent loop at 1+1: {report['speedup_vs_naive']:.2f}x, at 1+4: "
        f"{report['speedup_vs_naive_4_wingmen']:.2f}x (target >= {SPEEDUP_TARGET:g}x at 1+1): "
        f"{verdict(report['meets_speedup_target'])}"
    )
    for v, label in (("compiled", "sac.backward = 'compiled'"), ("compiled_bf16", "the same with sac.bf16 = true")):
        if f"joint_updates_per_s_{v}" not in report:
            continue
        at4 = report.get(f"joint_updates_per_s_{v}_4_wingmen")
        console.print(
            f"{label} (compiled in {report['compile_s']['joint_' + v]:.1f} s): {report['joint_updates_per_s_' + v]:,.1f}/s at 1+1 "
            f"({report['speedup_vs_naive_' + v]:.2f}x the naive loop; update only {report['update_only_per_s_' + v]:,.1f}/s)"
            + (f", {at4:,.1f}/s at 1+4 ({report[f'speedup_vs_naive_{v}_4_wingmen']:.2f}x)" if at4 else "")
            + f": >= {UPDATES_TARGET:g}/s {verdict(report[f'meets_updates_target_{v}'])}, "
            f">= {SPEEDUP_TARGET:g}x {verdict(report[f'meets_speedup_target_{v}'])}"
        )
    console.print(f"runtime {report['runtime_s']:.1f} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the JSON object")
    parser.add_argument("--quick", action="store_true", help="smoke test: 2 repeats of 0.3 s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per measurement (default 5; quick 2)")
    parser.add_argument("--budget", type=float, default=None, help="seconds per timed run (default 2; quick 0.3)")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: usable cores)")
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile variants (about 30 s each, cold)")
    args = parser.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (2 if args.quick else 5)
    budget = args.budget if args.budget is not None else (0.3 if args.quick else 2.0)
    threads = args.threads if args.threads is not None else usable_cpus()
    if repeats < 1 or budget <= 0 or threads < 1:
        parser.error("--repeats and --threads must be >= 1 and --budget > 0")
    warmup = 0.0 if args.quick else min(0.5, budget)  # 0: one update per variant
    torch.set_num_threads(threads)

    def progress(msg: str) -> None:
        if not args.json:
            print(msg, file=sys.stderr, flush=True)

    machine = machine_info()  # before timing, so the load average is the other jobs' load
    t_start = time.perf_counter()
    results = []
    for wingmen in WINGMEN:
        progress(f"timing 1 leader + {wingmen} wingmen ...")
        if args.no_compile:
            compiled = ()
        elif args.quick:  # the float32 compiled variant at 1 + 1 only
            compiled = ("joint_compiled",) if wingmen == 1 else ()
        else:
            compiled = tuple(COMPILED)
        results.append(bench_swarm(wingmen, repeats=repeats, budget=budget, warmup=warmup, seed=args.seed, compiled=compiled))
    r1, r4 = results
    report = {
        "benchmark": "swarmctl.learner.sac.SacLearner.update",
        "joint_updates_per_s": r1["joint"]["updates_per_s"],
        "update_only_per_s": r1["joint_update_only"]["updates_per_s"],
        "naive_updates_per_s": r1["naive"]["updates_per_s"],
        "naive_update_only_per_s": r1["naive_update_only"]["updates_per_s"],
        "speedup_vs_naive": r1["speedup_vs_naive"],
        "joint_updates_per_s_autograd": r1["joint_autograd"]["updates_per_s"],
        "speedup_vs_autograd": r1["joint"]["updates_per_s"] / r1["joint_autograd"]["updates_per_s"],
        "joint_updates_per_s_autograd_4_wingmen": r4["joint_autograd"]["updates_per_s"],
        "backward": SacConfig().backward,
        **compiled_keys(r1, r4),
        "compile_s": r1["compile_s"],
        "joint_updates_per_s_bf16": r1["joint_bf16"]["updates_per_s"],
        "joint_updates_per_s_plain_critics": r1["joint_plain_critics"]["updates_per_s"],
        "speedup_vs_naive_plain_critics": r1["joint_plain_critics"]["updates_per_s"] / r1["naive"]["updates_per_s"],
        "joint_updates_per_s_4_wingmen": r4["joint"]["updates_per_s"],
        "update_only_per_s_4_wingmen": r4["joint_update_only"]["updates_per_s"],
        "naive_updates_per_s_4_wingmen": r4["naive"]["updates_per_s"],
        "naive_update_only_per_s_4_wingmen": r4["naive_update_only"]["updates_per_s"],
        "speedup_vs_naive_4_wingmen": r4["speedup_vs_naive"],
        "gflop_per_update": r1["gflop_per_update"],
        "matmul_floor_updates_per_s": r1["matmul_floor"]["updates_per_s"],
        "matmul_gflop_per_s": r1["matmul_gflop_per_s"],
        "matmul_share": r1["matmul_share"],
        "observation_dim": OBS,
        "meets_updates_target": bool(r1["joint"]["updates_per_s"] >= UPDATES_TARGET),
        "meets_speedup_target": bool(r1["speedup_vs_naive"] >= SPEEDUP_TARGET),
        "meets_speedup_target_4_wingmen": bool(r4["speedup_vs_naive"] >= SPEEDUP_TARGET),
        **{f"meets_{t}_target_{v}": bool(ok) for v in ("compiled", "compiled_bf16") if f"joint_{v}" in r1 for t, ok in (
            ("updates", r1[f"joint_{v}"]["updates_per_s"] >= UPDATES_TARGET),
            ("speedup", r1[f"joint_{v}"]["updates_per_s"] >= SPEEDUP_TARGET * r1["naive"]["updates_per_s"]),
        )},
        "targets": {"joint_updates_per_s": UPDATES_TARGET, "speedup_vs_naive": SPEEDUP_TARGET},
        "torch_threads": torch.get_num_threads(),
        "batch_size": BATCH_SIZE,
        "replay": {"capacity": REPLAY_CAPACITY, "filled": REPLAY_FILL, "contents": "uniform random transitions"},
        "repeats": repeats,
        "budget_s": budget,
        "warmup_s": warmup,
        "statistic": "median",
        "quick": bool(args.quick),
        "seed": args.seed,
        "joint_update": "SacLearner.update(sample_batch(replay, SacConfig(), rng)), 3-step samples: every role once",
        "naive_update": "per agent (leader + each wingman) nn.Linear nets and Adams, agents updated in a Python loop",
        "machine": machine,
        "results": results,
    }
    report["runtime_s"] = time.perf_counter() - t_start
    if not args.json:
        print_table(report)
    print(json.dumps(rounded(report), separators=(",", ":")), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
